"""The simulation runs behind the notebooks, defined once so that every
notebook asking for a table's runs asks for the *same* configurations and the
cache (:mod:`sfo_repro.experiments`) is shared: Table II's runs feed notebooks
2, 5 and 7; Table III's feed 3 and 7 (its r = 0.015 m run is Table II's
placement run); Table I's Markov runs in ``physical`` are the Markov part of
the example data set's run.
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from sfo_repro.environments import TABLE_II_ENVS
from sfo_repro.errors import UserInputError
from sfo_repro.policies import SIM_POLICIES

from sfo_repro.experiments import PAPER, Execution

#: Table III's radii, metres (the paper's), environment and policy (:data:`sfo_repro.experiments.PAPER`).
TABLE_III_RADII = PAPER.table3_radii
TABLE_III_ENV, TABLE_III_POLICY = PAPER.table3_env, PAPER.table3_policy


def table2_runs(n_trials: int, execution: Execution = Execution(), *, envs: Sequence[str] = TABLE_II_ENVS,
                policies: Sequence[str] = SIM_POLICIES) -> pd.DataFrame:
    """Attempt log of ``n_trials`` heaps of each Table II policy in each
    Table II environment (radius 0.015 m), one cached run per environment."""
    from sfo_repro.experiments import simulate

    return pd.concat([simulate(env, list(policies), n_trials, execution) for env in envs], ignore_index=True)


def table3_runs(n_trials: int, radii: Sequence[float] = TABLE_III_RADII,
                execution: Execution = Execution()) -> pd.DataFrame:
    """Attempt log of ``n_trials`` heaps of the circle policy in the placement
    environment for each radius (metres; one cached run per radius). The
    ``radius`` column tells the runs apart."""
    from sfo_repro.experiments import simulate

    radii = list(radii)
    bad = [r for r in radii if isinstance(r, bool) or not isinstance(r, (int, float)) or not r > 0]
    if not radii or bad:
        raise UserInputError(f"parameter 'radii': a non-empty list of positive numbers of metres, got {radii!r}")
    if len(set(radii)) != len(radii):
        raise UserInputError(f"parameter 'radii': repeated radius in {radii!r}")
    return pd.concat([simulate(TABLE_III_ENV, [TABLE_III_POLICY], n_trials, execution, radius=float(r))
                      for r in radii], ignore_index=True)


def table1_runs(n_trials: int, execution: Execution = Execution()) -> pd.DataFrame:
    """Attempt log of ``n_trials`` Markov heaps in the ``physical`` environment
    (one suction cup and one parallel jaw, like the robot of Table I)."""
    from sfo_repro.experiments import simulate

    return simulate("physical", ["markov"], n_trials, execution)
