"""The ``egad_prisms`` set: 100 unions of convex prisms scored with EGAD-style
measures (the ``egad`` set up to simulator version 13, kept for the
sensitivity study; the ``egad`` set is now :mod:`sfo_repro.objects.egad`,
built from evolved CPPN genomes).

EGAD (Morrison et al. 2020, dougsm/egad) is not installable offline, so the
set is regenerated from its published definitions:

* geometric complexity H = Shannon entropy (bits) of a 512-bin histogram of
  per-vertex angular deficits over [-2 pi, 2 pi]
  (:func:`geometry.geometric_complexity`, on the *unsubdivided* union of
  the parts' surfaces; a point where parts meet counts once per part);
  level = ``int(clip(H - 1, 0, 4) / 4 * 25)`` clipped to 0 .. 24;
* grasp difficulty = 75th percentile of the Ferrari-Canny quality of 100
  sampled antipodal parallel-jaw grasps, mu = 0.5
  (:func:`geometry.grasp_qualities`); lower = harder;
* the 4 hardest of each level: 25 x 4 = 100 objects, scaled to 0.1 m
  largest extent.

Candidates
----------
Candidate ``j`` draws from ``object_rng(EGAD_SEED, j)``: a *knob*
``c in [0, 1]`` (``u ** 2``, u uniform, for the first ``EgadSettings.initial_pool``
candidates) sets how complex it is: ``k = 1 + floor(c * max_pieces)``
convex pieces, each a prism over a convex polygon (regular with probability
``1 - c``, else irregular, with ``3 + floor(c * u * 13)`` sides), tapered
(top scaled by ``1 - taper``), cut by ``floor(c * u * 6)`` random planes
near its corners, and jittered; pieces are rotated randomly and placed to
overlap their neighbours. Parts are convex hulls, convex by construction.
The *measured* entropy, not ``c``, assigns the level. Levels holding fewer
than ``pool_per_level`` candidates then get aimed candidates: ``c`` drawn
around the knob values of the candidates that landed nearest that level,
until every level is full or ``max_candidates`` is reached (then a
:class:`RuntimeError` names the short levels, if any has fewer than 4).

Only the first ``pool_per_level`` candidates of each level (in candidate
order) are scored for difficulty; the 4 with the lowest difficulty are kept.
Many hard candidates score exactly 0 (fewer than 25 % of their sampled
grasps are in force closure within 0.1 m, e.g. triangular prisms), so ties
are broken by the mean quality over all sampled grasps (lower = harder),
then by candidate index. Each object's ``extra`` holds ``complexity``
(bits), ``candidate`` (index), ``params`` (the generator's) and
``pool_difficulties`` (``[candidate, difficulty, mean quality]`` for its
level's scored pool, so tests can check the selection). Mass from :data:`sets.PHYSICAL`'s density range; friction
is the quality's mu (0.5), so simulated contacts match the measure.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from sfo_repro.objects import geometry
from sfo_repro.objects.geometry import COMPLEXITY, GRASP, convex_part
from sfo_repro.objects.model import ObjectModel, ObjectSet
from sfo_repro.objects.toolkit import PHYSICAL, assemble_object, make_set, object_rng

#: Seed of every draw in the set (EGAD's arXiv number, 2003.01314).
EGAD_SEED = 2003_01314


@dataclass(frozen=True)
class EgadSettings:
    """Size of the pool and of the objects.

    per_level : objects kept per level (4: EGAD's 25 x 25 grid holds up to 4
        meshes per cell, so "100 hardest over 25 levels" = 4 per level).
    pool_per_level : candidates scored per level; the kept 4 are the hardest
        of these (8: selection is meaningful while the build stays ~30 s).
    initial_pool : candidates with a uniform knob before aiming at levels.
    max_candidates : give up (RuntimeError) after this many candidates.
    extent : metres, EGAD's largest extent.
    max_pieces : pieces at knob c = 1.
    """

    per_level: int = 4
    pool_per_level: int = 8
    initial_pool: int = 300
    max_candidates: int = 6000
    extent: float = 0.1
    max_pieces: int = 5


EGAD = EgadSettings()


def _polygon(rng: np.random.Generator, n: int, regular: bool) -> np.ndarray:
    """(n, 2) vertices of a convex polygon, counter-clockwise, radius ~1."""
    if regular:
        th = 2 * np.pi * np.arange(n) / n
        return np.c_[np.cos(th), np.sin(th)]
    th = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = rng.uniform(0.7, 1.0, n)
    return np.c_[r * np.cos(th), r * np.sin(th)]


def _cut(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Cut a convex point set's hull by a random plane near one of its
    corners; returns the kept vertices plus the plane's intersections with
    the hull's edges."""
    v, f = convex_part(points)
    c = v.mean(0)
    corner = v[rng.integers(len(v))]
    n = corner - c
    n = n / np.linalg.norm(n) + rng.normal(scale=0.3, size=3)
    n /= np.linalg.norm(n)
    depth = (v @ n).max() - rng.uniform(0.1, 0.35) * np.ptp(v @ n)
    s = v @ n - depth
    edges = np.unique(np.sort(np.r_[f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1), axis=0)
    a, b = edges[:, 0], edges[:, 1]
    cross = (s[a] > 0) != (s[b] > 0)
    t = s[a][cross] / (s[a][cross] - s[b][cross])
    new = v[a][cross] + t[:, None] * (v[b][cross] - v[a][cross])
    return np.r_[v[s <= 0], new]


def candidate_parts(knob: float, rng: np.random.Generator) -> tuple[list, dict]:
    """Convex parts of one candidate with complexity knob ``knob`` in [0, 1],
    and the generator parameters (JSON-ready)."""
    k = 1 + int(knob * EGAD.max_pieces * 0.999)
    parts, pieces = [], []
    centre = np.zeros(3)
    for i in range(k):
        regular = bool(rng.random() >= knob)
        n = 4 if (regular and rng.random() < 0.5) else 3 + int(knob * rng.random() * 13)
        taper = 0.0 if regular else float(rng.uniform(0, 0.5) * knob)
        cuts = int(knob * rng.random() * 6)
        jitter = float(knob * rng.uniform(0, 0.08))
        height = float(rng.uniform(0.4, 1.5))
        poly = _polygon(rng, n, regular) * rng.uniform(0.5, 1.0, 2)
        top = poly * (1 - taper) + (0 if regular else rng.normal(scale=0.1 * knob, size=2))
        pts = np.r_[np.c_[poly, np.zeros(n)], np.c_[top, np.full(n, height)]]
        for _ in range(cuts):
            pts = _cut(pts, rng)
        pts = pts + rng.normal(scale=jitter, size=pts.shape)
        if i:
            rot = geometry.random_rotation(rng)
            pts = (pts - pts.mean(0)) @ rot.T
            # overlap the previous piece: centre within ~half its size
            centre = centre + rng.normal(size=3) * 0.35
        pts = pts - pts.mean(0) + centre
        parts.append(convex_part(pts))
        pieces.append({"sides": n, "regular": regular, "taper": taper, "cuts": cuts, "jitter": jitter, "height": height})
    return parts, {"knob": float(knob), "pieces": pieces}


@dataclass(frozen=True)
class Candidate:
    """One scored-for-complexity candidate (internal to the build)."""

    index: int
    parts: tuple
    params: dict
    complexity: float
    level: int


def make_candidate(index: int, knob: float | None) -> Candidate | None:
    """Candidate ``index``; ``knob=None`` draws it uniformly. ``None`` if the
    draw is degenerate (a flat piece), which the caller skips."""
    rng = object_rng(EGAD_SEED, index)
    aimed = knob is not None
    if not aimed:
        knob = float(rng.random()) ** 2  # entropy saturates fast in the knob
    try:
        parts, params = candidate_parts(knob, rng)
        params["aimed"] = aimed
        # complexity at the final size: deficits are scale-free, but the
        # thickness checks are not
        parts = geometry.centre_parts(geometry.scale_parts(parts, EGAD.extent))
        for v, f in parts:
            geometry.check_part(v, f)
    except geometry.DegeneratePartError:
        return None
    h = geometry.geometric_complexity(parts)
    return Candidate(index, tuple(parts), params, h, geometry.complexity_level(h))


def _difficulty(cand: Candidate) -> tuple[float, float]:
    """(difficulty, mean quality) of a candidate."""
    rng = object_rng(EGAD_SEED + 1, cand.index)  # grasp sampling: its own stream
    q = geometry.grasp_qualities(cand.parts, rng)
    return geometry.grasp_difficulty(q), float(q.mean())


def candidate_pool(progress: bool = False) -> dict[int, list[Candidate]]:
    """Level -> the first ``pool_per_level`` candidates (candidate order)."""
    levels = COMPLEXITY.levels
    pools: dict[int, list[Candidate]] = {lv: [] for lv in range(levels)}
    knobs: dict[int, list[float]] = {lv: [] for lv in range(levels)}
    index = 0
    bar = None
    if progress:
        from sfo_repro.progress import tqdm

        bar = tqdm(total=levels * EGAD.pool_per_level, desc="egad candidates", unit="cand", file=sys.stderr)

    def add(c: Candidate | None):
        if c is None:
            return
        knobs[c.level].append(c.params["knob"])
        if len(pools[c.level]) < EGAD.pool_per_level:
            pools[c.level].append(c)
            if bar is not None:
                bar.update(1)

    while index < EGAD.initial_pool:
        add(make_candidate(index, None))
        index += 1
    while index < EGAD.max_candidates:
        short = [lv for lv in range(levels) if len(pools[lv]) < EGAD.pool_per_level]
        if not short:
            break
        for lv in short:
            aim = _aim(knobs, lv, object_rng(EGAD_SEED + 2, index))
            add(make_candidate(index, aim))
            index += 1
    if bar is not None:
        bar.close()
    thin = {lv: len(p) for lv, p in pools.items() if len(p) < EGAD.per_level}
    if thin:
        raise RuntimeError(f"egad: after {index} candidates these levels hold fewer than {EGAD.per_level}: {thin}")
    return pools


def _aim(knobs: dict[int, list[float]], level: int, rng: np.random.Generator) -> float:
    """A knob aimed at ``level``: near the knobs of candidates that landed in
    the nearest populated levels (interpolated), with spread."""
    near = []
    for d in range(COMPLEXITY.levels):
        for lv in (level - d, level + d):
            if 0 <= lv < COMPLEXITY.levels and knobs[lv]:
                near.extend(knobs[lv])
        if len(near) >= 3:
            break
    centre = float(np.median(near)) if near else rng.random()
    return float(np.clip(centre + rng.normal(scale=0.08), 0.0, 1.0))


def build_egad_prisms_set(progress: bool = False, workers: int | None = None) -> ObjectSet:
    """Build the ``egad_prisms`` set: 25 levels x the 4 hardest of each level's pool.

    workers : processes for the difficulty scoring (default: ``min(2,
        cpu_count)``; 1 = in-process). Results do not depend on it.
    """
    import os

    pools = candidate_pool(progress=progress)
    flat = [c for lv in range(COMPLEXITY.levels) for c in pools[lv]]
    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    it = flat
    if workers > 1:
        import multiprocessing as mp

        with mp.get_context("fork" if sys.platform != "win32" else "spawn").Pool(workers) as pool:
            diffs = list(_progress(pool.imap(_difficulty, flat, chunksize=4), len(flat), progress))
    else:
        diffs = [_difficulty(c) for c in _progress(it, len(flat), progress)]
    score = {c.index: d for c, d in zip(flat, diffs)}
    objects: list[ObjectModel] = []
    for lv in range(COMPLEXITY.levels):
        pool = pools[lv]
        ranked = sorted(pool, key=lambda c: (*score[c.index], c.index))[: EGAD.per_level]
        pool_d = [[c.index, *score[c.index]] for c in pool]
        for cand in ranked:
            oid = len(objects)
            rng = object_rng(EGAD_SEED + 3, cand.index)
            objects.append(assemble_object(
                oid, f"egadprism-{oid:03d}", f"egad-prisms:level{lv:02d}", list(cand.parts),
                largest_extent=EGAD.extent, density=rng.uniform(*PHYSICAL.density_range),
                friction=GRASP.mu, complexity_level=lv, difficulty=score[cand.index][0],
                extra={"complexity": cand.complexity, "candidate": cand.index, "params": cand.params,
                       "pool_difficulties": pool_d},
            ))
    return make_set("egad_prisms", objects)


def _progress(it, total, on):
    if not on:
        return it
    from sfo_repro.progress import tqdm

    return tqdm(it, total=total, desc="egad grasp difficulty", unit="cand", file=sys.stderr)
