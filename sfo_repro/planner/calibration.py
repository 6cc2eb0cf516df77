"""One probability scale across grippers: the analytic quality mapped to a
calibrated success probability per gripper kind, as Dex-Net 4.0 compares its
GQ-CNNs' predicted success probabilities across grippers.

The map is Platt's logistic ``p = 1 / (1 + exp(-(a + b q)))`` per gripper
kind (``"suction"``, ``"jaw"``), ``b >= 0`` (strictly increasing when
``b > 0``, so it re-ranks grasps *between* grippers and never within one, and
creates no ties the analytic scores did not have). It is fitted by maximum
likelihood on labelled grasps of ``plain`` heaps (standard objects, no policy
comparison) whose root seed :data:`CALIBRATION_SEED` no evaluation uses:

* the heap states are the ones Markov visits with the analytic ranking;
* at each new heap state every candidate the planner returns (up to
  ``max_candidates`` per gripper) is executed ``draws`` times in the
  simulator with the robot's execution noise, without changing the world
  (:func:`sfo_repro.sim.outcome.evaluate`); a label is one success or
  failure.

The shipped fit (``calibration.json`` next to this module) records its seed,
heap count, draws, the fitted ``(a, b)`` and a binned reliability table per
kind for the calibration-curve figure
(:func:`sfo_repro.report.baseline.calibration_figure`). Refit with::

    sfo-repro calibrate-planner --heaps 30 --out sfo_repro/planner/calibration.json --force

(:mod:`sfo_repro.studies.calibrate` labels the grasps; it needs the simulator).

:func:`calibration_digest` keys runs that use the map.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

#: Root seed of the calibration heaps (evaluation runs use 0 for the paper's
#: tables, and small seeds such as 5 and 21 for studies; never this one).
CALIBRATION_SEED = 7_340_033
#: The environment calibrated on: standard objects, the only target the brief allows.
CALIBRATION_ENV = "plain"
CALIBRATION_FILE = Path(__file__).with_name("calibration.json")
#: Bin edges of the shipped reliability table (analytic quality).
BIN_EDGES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


@dataclass(frozen=True)
class Platt:
    """``p(q) = 1 / (1 + exp(-(a + b q)))``; ``b >= 0``."""

    a: float
    b: float

    def __call__(self, q):
        q = np.asarray(q, np.float64)
        return 1.0 / (1.0 + np.exp(-(self.a + self.b * q)))


def fit_platt(quality: np.ndarray, success: np.ndarray, *, iterations: int = 100) -> Platt:
    """Maximum-likelihood logistic fit of ``success`` (0/1) on ``quality``
    (Newton's method on the two parameters, a tiny ridge for separable data).
    A fitted slope below 0 is clipped to 0 with the intercept refitted (then
    the map is the constant success rate)."""
    q = np.asarray(quality, np.float64)
    y = np.asarray(success, np.float64)
    if len(q) == 0:
        raise ValueError("no labelled grasps to fit")
    X = np.column_stack([np.ones_like(q), q])
    w = np.zeros(2)
    ridge = 1e-6 * len(q)
    for _ in range(iterations):
        p = 1.0 / (1.0 + np.exp(-(X @ w)))
        grad = X.T @ (y - p) - ridge * w
        hess = (X * (p * (1 - p))[:, None]).T @ X + ridge * np.eye(2)
        step = np.linalg.solve(hess, grad)
        w += step
        if np.abs(step).max() < 1e-10:
            break
    if w[1] < 0:
        rate = np.clip(y.mean(), 1e-6, 1 - 1e-6)
        return Platt(float(np.log(rate / (1 - rate))), 0.0)
    return Platt(float(w[0]), float(w[1]))


def reliability_table(quality: np.ndarray, success: np.ndarray, edges=BIN_EDGES) -> list[dict]:
    """Per bin of analytic quality: its edges, the count and the successes."""
    q = np.asarray(quality, np.float64)
    y = np.asarray(success, bool)
    idx = np.clip(np.digitize(q, edges[1:-1]), 0, len(edges) - 2)
    return [{"lo": edges[i], "hi": edges[i + 1], "n": int((idx == i).sum()), "successes": int(y[idx == i].sum())}
            for i in range(len(edges) - 1)]


@dataclass(frozen=True)
class Calibration:
    """The per-kind maps and their record (what ``calibration.json`` holds)."""

    maps: dict
    record: dict

    def probability(self, kind: str, quality):
        """Calibrated success probability of analytic ``quality`` for a
        gripper of ``kind``; raises KeyError for an uncalibrated kind."""
        return self.maps[kind](quality)


@lru_cache(maxsize=4)
def _load(path: str) -> Calibration:
    record = json.loads(Path(path).read_text())
    maps = {k: Platt(v["a"], v["b"]) for k, v in record["maps"].items()}
    return Calibration(maps=maps, record=record)


def load_calibration(path: str | Path | None = None) -> Calibration:
    """The shipped calibration (or the one at ``path``), read once."""
    return _load(str(CALIBRATION_FILE if path is None else Path(path)))


def calibration_digest(path: str | Path | None = None) -> str:
    """SHA-256 (hex, 16 characters) of the calibration file: a run whose
    planner ranks by calibrated probability depends on it."""
    return hashlib.sha256(Path(CALIBRATION_FILE if path is None else path).read_bytes()).hexdigest()[:16]


def fit_calibration(labels: dict[str, tuple[np.ndarray, np.ndarray]], meta: dict) -> dict:
    """The record ``calibration.json`` holds: per kind the Platt map, the
    label count and success rate, and the reliability table; plus ``meta``."""
    maps = {}
    for kind, (q, y) in sorted(labels.items()):
        m = fit_platt(q, y)
        maps[kind] = {"a": m.a, "b": m.b, "n": int(len(q)), "success_rate": float(np.mean(y)),
                      "table": reliability_table(q, y)}
    return {**meta, "maps": maps}
