"""Whether a planner change may become the default: the calibration rule
(``sfo-repro planner-decision``).

The developers' brief allows one calibration target, Dex-Net 4.0's published
reliability on standard objects (about 95 %), and only the planner may be
fitted to it. So a planner change (another ranking, another jaw sampler, a
finer camera) becomes the default only when it raises the Markov policy's
**fresh-state success** in ``plain`` (uncoded sfo objects; the grasps made on
a fresh heap state, :func:`sfo_repro.metrics.fresh_state_attempts`) beyond
chance, on heaps that no training, calibration or evaluation uses, and this
is decided before any policy comparison is looked at. Nothing here reads a
policy comparison: one policy, one environment.

The rule: both settings clear the same ``heaps`` heaps of root seed ``seed``
(trial ``i`` is heap ``i`` under both: common random numbers); each heap's
fresh-state success rate is a paired value, and the candidate is **adopted**
when the 95 % percentile-bootstrap interval of the mean paired difference
(candidate minus default, :func:`sfo_repro.stats.bootstrap_compare`, paired by
heap) lies above 0. A heap with no fresh-state attempt under one setting is
NaN there and left out of that setting's mean (in every resample too). The pooled rates per gripper are reported beside
it, and the wall time of both runs, since a change must also keep its cost.

Seeds: :data:`DECISION_SEED` by default, a constant of its own. The training
and calibration seeds are refused (not held out); the paper's evaluation
seeds are allowed with a warning in the result's lines, since the decision
then looks at heaps a table reports.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from sfo_repro.errors import UserInputError

#: Root seed of the decision's ``plain`` heaps (a new constant: no table, study,
#: training set or calibration uses it).
DECISION_SEED = 9_437_189
#: The environment of the calibration target.
DECISION_ENV = "plain"
#: The one policy the rule looks at.
DECISION_POLICY = "markov"


def _training_seeds() -> dict[int, str]:
    from sfo_repro.planner.calibration import CALIBRATION_SEED
    from sfo_repro.studies.gqcnn_labels import GQCNN_HELDOUT_SEED, GQCNN_SEED

    return {CALIBRATION_SEED: "the planner calibration's", GQCNN_SEED: "the grasp-quality network's training",
            GQCNN_HELDOUT_SEED: "the grasp-quality network's validation report"}


def check_seed(seed: int) -> None:
    """Refuse the seeds of the planner's training and calibration heaps."""
    used = _training_seeds().get(int(seed))
    if used:
        raise UserInputError(f"seed {seed} is {used} seed: the decision needs heaps the planner was not fitted on "
                             f"(default {DECISION_SEED})")


def per_heap_fresh_success(log: pd.DataFrame, n_heaps: int) -> np.ndarray:
    """(n_heaps,) fresh-state success rate of each heap ``0 .. n_heaps - 1``
    of an attempt log (NaN for a heap without a fresh-state attempt)."""
    from sfo_repro.metrics import fresh_state_attempts

    fresh = fresh_state_attempts(log)
    rate = fresh.groupby("trial")["success"].mean()
    return rate.reindex(range(n_heaps)).to_numpy(dtype=float)


@dataclass
class Decision:
    """The rule's answer for one candidate change.

    default, candidate : (n_heaps,) per-heap fresh-state success.
    difference : :class:`sfo_repro.stats.BootstrapResult` of candidate - default.
    pooled : per setting ("default", "candidate") and gripper ("all" too):
        (successes, fresh-state attempts).
    wall_s : per setting, the simulation's wall time (0 when it came from the cache).
    """

    assignments: tuple[str, ...]
    seed: int
    heaps: int
    default: np.ndarray
    candidate: np.ndarray
    difference: object
    pooled: dict = field(default_factory=dict)
    wall_s: dict = field(default_factory=dict)

    @property
    def adopt(self) -> bool:
        return bool(self.difference.low > 0)

    def lines(self) -> list[str]:
        d = self.difference
        out = [f"{DECISION_ENV}, {DECISION_POLICY}, {self.heaps} heaps of seed {self.seed}: "
               f"fresh-state success, default against {' '.join(self.assignments)}"]
        from sfo_repro.studies.gqcnn_labels import EVALUATION_SEEDS

        if self.seed in EVALUATION_SEEDS:
            out.append(f"  note: seed {self.seed} is an evaluation seed; the rule wants heaps no table reports")
        for name in ("default", "candidate"):
            parts = []
            for gripper, (s, n) in self.pooled[name].items():
                parts.append(f"{gripper} {s / n:.3f} ({s}/{n})" if n else f"{gripper} -")
            out.append(f"  {name:9s} per-heap mean {np.nanmean(getattr(self, name)):.3f}; pooled "
                       + ", ".join(parts) + f"; {self.wall_s.get(name, 0.0):.0f} s")
        out.append(f"  difference {d.estimate:+.3f} [{d.low:+.3f}, {d.high:+.3f}] (95 %, {d.method}, "
                   f"{d.n_pairs} heaps)")
        out.append("  decision: ADOPT (the interval lies above 0)" if self.adopt
                   else "  decision: keep the default (the interval does not lie above 0)")
        return out


def _pooled(log: pd.DataFrame) -> dict[str, tuple[int, int]]:
    from sfo_repro.metrics import fresh_state_attempts

    fresh = fresh_state_attempts(log)
    out = {"all": (int(fresh["success"].sum()), int(len(fresh)))}
    for gripper, sel in fresh.groupby("gripper"):
        out[str(gripper)] = (int(sel["success"].sum()), int(len(sel)))
    return out


def decide(assignments: Sequence[str], heaps: int, *, seed: int = DECISION_SEED, workers: int = 1,
           rng: np.random.Generator | None = None, progress: bool = False) -> Decision:
    """Run the rule for the planner change ``assignments`` (``planner.PATH=VALUE``
    strings, :mod:`sfo_repro.variants`). Both runs go through the run cache."""
    import time

    from sfo_repro.experiments import Execution, simulate
    from sfo_repro.stats import bootstrap_compare

    assignments = tuple(assignments)
    if not assignments:
        raise UserInputError("give the candidate change as one or more --set planner.PATH=VALUE")
    bad = [a for a in assignments if not a.startswith("planner.")]
    if bad:
        raise UserInputError(f"only the planner may be fitted to the calibration target; not {', '.join(bad)}")
    check_seed(seed)
    ex = Execution(seed=seed, workers=workers, progress=progress)
    logs, wall = {}, {}
    for name, over in (("default", None), ("candidate", assignments)):
        t0 = time.perf_counter()
        logs[name] = simulate(DECISION_ENV, [DECISION_POLICY], heaps, ex, overrides=over)
        wall[name] = time.perf_counter() - t0
    a = per_heap_fresh_success(logs["default"], heaps)
    b = per_heap_fresh_success(logs["candidate"], heaps)
    rng = np.random.default_rng(np.random.SeedSequence(seed)) if rng is None else rng
    diff = bootstrap_compare(a, b, rng, paired=True)
    return Decision(assignments, seed, heaps, a, b, diff, {k: _pooled(v) for k, v in logs.items()}, wall)
