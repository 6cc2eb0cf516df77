"""Time per attempt.

The paper: "For simulated experiments, T is calculated by summing the planning
and execution times for each pick"; the values are not given. For physical
experiments T = number of picks x T_pick, T_pick = 12 s.

We use a deterministic model so that MPPH does not depend on the machine:
every simulated attempt costs ``plan_s + exec_s`` whatever its outcome (a
failed grasp still moves the arm to the bin and back). Measured wall time of
our own planner is logged separately (``wall_s``) and never enters MPPH.

Why 0.4 s + 1.2 s: Table II implies the paper's attempt time. E.g. the
EGAD non-Markov rows have reliability > 0.85 and MPPH 1077-1137, i.e. about
1,300 attempts an hour, 2.7 s an attempt at most; the SFO rows (reliability
< 0.5, MPPH 476-904) give 1.3-2.0 s an attempt. 1.6 s is inside that range;
it scales every MPPH by the same factor and changes no comparison.
"""

from __future__ import annotations

from dataclasses import dataclass

from sfo_repro.environments import EnvSpec


@dataclass(frozen=True)
class TimingModel:
    """plan_s : planning seconds per attempt. exec_s : execution seconds."""

    plan_s: float = 0.4
    exec_s: float = 1.2

    def attempt(self, env: EnvSpec) -> tuple[float, float]:
        """(plan_s, exec_s) for one attempt in ``env``; a fixed ``t_pick``
        (the physical protocol) is all execution."""
        if env.t_pick is not None:
            return 0.0, float(env.t_pick)
        return self.plan_s, self.exec_s
