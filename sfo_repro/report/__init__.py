"""The reproduction layer: what the notebooks call.

- :mod:`~sfo_repro.report.tables` -- Tables I, II, III and the Fig. 5 numbers,
  the paper's printed values beside ours, bootstrap intervals over trials
- :mod:`~sfo_repro.report.significance` -- every policy against Markov
  (paired in simulation, independent for physical logs), Holm-adjusted
  permutation p-values, heaps needed for 80 % power
- :mod:`~sfo_repro.report.claims` -- one row per claim of the paper with a
  verdict (reproduced / not reproduced / inconclusive)
- :mod:`~sfo_repro.report.figures` -- every figure, each a matplotlib ``Figure``
- :mod:`~sfo_repro.report.physical` -- the physical-trial CSVs in
  ``data/physical/`` and the SIMULATED example data set

Nothing here imports pybullet at module level; only the figure functions that
render heaps import :mod:`sfo_repro.sim` (inside the function).
"""

from __future__ import annotations



#: Value types a notebook parameter may have (papermill injects literals).
PARAMETER_TYPES = (bool, int, float, str, list, tuple, dict, type(None))


def notebook_parameters(namespace: dict, before: set[str]) -> dict:
    """The parameters a notebook was given, for :func:`sfo_repro.notebook_params.start`.

    namespace : the notebook's ``globals()``.
    before : the names that existed before the ``parameters`` cell (taken
        by the cell above it).
    Returns every name defined since whose value is a literal (modules,
    functions and classes imported meanwhile are not parameters) and that
    does not start with ``_``. Papermill injects given parameters *after*
    the parameters cell, including misspelt ones it only warns about; passing
    them all to ``start`` makes a misspelt name an error.
    """
    return {k: v for k, v in namespace.items()
            if k not in before and not k.startswith("_") and isinstance(v, PARAMETER_TYPES)}
