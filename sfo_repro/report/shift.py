"""How far a change of the simulator moved the tables: old vs new, cell by cell.

The project's rule for a speed change that alters the physics (solver
iterations, time step, skipped settling; first applied at SIM_VERSION 4) is
that the metrics must not shift beyond their intervals. :func:`table_shift`
compares two versions of a metric table that carry a point estimate and a
95 % interval per metric (``<m>``, ``<m>_low``, ``<m>_high``: Table II's and
Table III's CSV files) and reports, for every (key, metric) cell present in
both:

- ``old``, ``old_low``, ``old_high`` and ``new``, ``new_low``, ``new_high``;
- ``diff`` = new - old, and an approximate 95 % interval of it,
  ``diff ± z * sqrt(se_old^2 + se_new^2)`` with each ``se`` read off its
  interval as ``(high - low) / (2 z)`` (z = 1.959964). The two versions'
  trials are treated as independent: a physics change re-settles every heap,
  so trial ``i`` of the two versions no longer starts from the same poses,
  only from the same objects and drops (which makes the test conservative);
- ``shifted``: the difference's interval excludes 0.

With ``n`` cells compared at the 95 % level about ``0.05 n`` are expected to
be ``shifted`` by chance alone; :func:`shift_summary` states that number next
to the count. Cells whose interval is degenerate (both ends equal, e.g. a
median MSL that is the same integer in every resample) are compared on
``diff == 0``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from sfo_repro.errors import UserInputError
from sfo_repro.metrics import METRICS

if TYPE_CHECKING:  # pandas is imported where used: the CLI's --help stays instant
    import pandas as pd

#: z of a two-sided 95 % normal interval.
Z95 = 1.959963984540054

#: Metrics compared when the caller names none (the registry's: those both tables carry).
DEFAULT_METRICS = tuple(METRICS)

#: Columns that identify a row of Table II / Table III.
DEFAULT_KEYS = ("env", "policy", "radius")

SHIFT_COLUMNS = ["metric", "old", "old_low", "old_high", "new", "new_low", "new_high", "diff", "diff_low",
                 "diff_high", "shifted"]


def _se(low: float, high: float) -> float:
    return (high - low) / (2 * Z95)


def table_shift(old: pd.DataFrame, new: pd.DataFrame, *, metrics: Sequence[str] | None = None,
                keys: Sequence[str] | None = None) -> pd.DataFrame:
    """One row per (key..., metric) present in both tables (columns: the keys,
    then :data:`SHIFT_COLUMNS`). Raises :class:`UserInputError` when the
    tables share no key column, no metric, or no row."""
    import pandas as pd

    keys = [k for k in (keys or DEFAULT_KEYS) if k in old.columns and k in new.columns]
    if not keys:
        raise UserInputError(f"the tables share none of the key columns {list(keys or DEFAULT_KEYS)}")
    wanted = list(metrics or DEFAULT_METRICS)
    usable = [m for m in wanted if all(c in t.columns for t in (old, new) for c in (m, f"{m}_low", f"{m}_high"))]
    if not usable:
        raise UserInputError(f"no metric of {wanted} has <metric>, <metric>_low and <metric>_high in both tables")
    merged = old.merge(new, on=keys, suffixes=("_old", "_new"))
    if merged.empty:
        raise UserInputError(f"the tables share no row (keys {keys})")
    rows = []
    for _, r in merged.iterrows():
        for m in usable:
            o, ol, oh = (float(r[f"{m}{s}_old"]) for s in ("", "_low", "_high"))
            n, nl, nh = (float(r[f"{m}{s}_new"]) for s in ("", "_low", "_high"))
            if not all(math.isfinite(v) for v in (o, ol, oh, n, nl, nh)):
                continue
            d = n - o
            half = Z95 * math.hypot(_se(ol, oh), _se(nl, nh))
            shifted = (d != 0) if half == 0 else not (d - half <= 0 <= d + half)
            rows.append({**{k: r[k] for k in keys}, "metric": m, "old": o, "old_low": ol, "old_high": oh,
                         "new": n, "new_low": nl, "new_high": nh, "diff": d, "diff_low": d - half,
                         "diff_high": d + half, "shifted": bool(shifted)})
    return pd.DataFrame(rows, columns=keys + SHIFT_COLUMNS)


def shift_summary(shift: pd.DataFrame) -> str:
    """One sentence: cells shifted, cells compared, and how many chance alone
    would shift at the 95 % level."""
    n = len(shift)
    k = int(shift["shifted"].sum()) if n else 0
    return (f"{k} of {n} cells shifted beyond their 95 % intervals "
            f"(about {0.05 * n:.1f} expected by chance alone)")
