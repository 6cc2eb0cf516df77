"""EGAD's search: MAP-Elites over complexity x difficulty with NEAT-evolved
CPPNs (dougsm/egad ``scripts/generate_dataset.py``, ``egad/reproduction.py``).

One generation, as EGAD runs it:

1. every genome of the population (100) becomes a mesh
   (:func:`sfo_repro.objects.cppn.genome_mesh`); empty or non-watertight
   shapes are dropped (EGAD: fitness 0);
2. each mesh gets its complexity (angular-deficit entropy), its difficulty
   (Dex-Net antipodal sampling + Ferrari-Canny,
   :func:`sfo_repro.objects.geometry.egad_difficulty`; a mesh with no
   sampled grasp is dropped, as EGAD's interface script then fails) and its
   diversity: the mean distance to its ``neighbours`` (10) nearest meshes in
   the pool as the pool stood before this generation (1 if the pool is
   empty);
3. a mesh with diversity > ``div_threshold`` (0), and not identical to a
   pool member or to a mesh admitted earlier in the generation
   (:func:`mesh_digest`; the search that made the shipped genomes had no such
   check, so its 100 objects hold 96 distinct meshes), enters its cell
   ``(complexity cell, difficulty cell)`` if the cell is empty or its
   diversity is at least the cell's lowest; then, while some cell holds
   more than ``cell_size`` (4), diversities are recomputed over the whole
   pool and the least diverse member of the over-full cell whose least
   diverse member is lowest is removed;
4. the parents are the pool's genomes plus the population just evaluated;
   each of the 100 children has a parent drawn uniformly, and with
   probability 0.5 a second one for crossover (else it is a copy of the
   first), then neat-python's mutation (EGAD's ``MAPReproduction``). A
   genome's fitness is its diversity (0 if dropped), which decides which
   parent leads in neat-python's crossover.

**Diversity substitute.** EGAD's similarity is a Reeb-graph comparison run
in Java (``egad/reeb.py``); we cannot run it. Our distance between two
meshes is half the L1 distance between their D2 shape distributions (Osada
et al. 2002: the histogram of distances between random surface point
pairs, :func:`d2_descriptor`), in [0, 1] like ``1 - similarity``.

**Randomness.** neat-python draws from Python's :mod:`random`; it is
reseeded at the start of every generation from ``SeedSequence(seed,
(generation,))``, so a run resumed from its checkpoint continues exactly as
an uninterrupted run would. Each mesh's difficulty and descriptor draw from
:func:`mesh_rng` of the generation and the genome's index in it.

The checkpoint (JSON, rewritten atomically after every generation) holds
the pool, the population, the innovation and node counters and the
per-generation timings.
"""

from __future__ import annotations

import json
import os
import random
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

#: Seed of the search (EGAD's arXiv number, 2003.01314).
EGAD_SEED = 2003_01314


@dataclass(frozen=True)
class SearchSettings:
    """MAP-Elites constants (``generate_dataset.py``'s arguments).

    complexity_dims, difficulty_dims : grid (25 x 25).
    cell_size : meshes kept per cell (4).
    neighbours : diversity = mean distance to this many nearest (10).
    div_threshold : a mesh enters the map only above it (0.0).
    d2_pairs, d2_bins : the D2 descriptor (our substitute for Reeb graphs):
        point pairs and histogram bins over [0, sqrt(3) x 0.1 m].
    """

    complexity_dims: int = 25
    difficulty_dims: int = 25
    cell_size: int = 4
    neighbours: int = 10
    div_threshold: float = 0.0
    d2_pairs: int = 4096
    d2_bins: int = 32


SEARCH = SearchSettings()


def mesh_rng(seed: int, generation: int, index: int, stream: int) -> np.random.Generator:
    """The generator of mesh ``index`` of ``generation``; ``stream`` 0 =
    difficulty, 1 = D2 descriptor."""
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(generation, index, stream)))


def d2_descriptor(vertices, faces, rng: np.random.Generator, settings: SearchSettings = SEARCH) -> np.ndarray:
    """D2 shape distribution: ``(d2_bins,)`` histogram (sums to 1) of the
    distances between ``d2_pairs`` pairs of area-uniform surface points, over
    ``[0, sqrt(3) * 0.1]`` m (the diagonal of EGAD's 0.1 m box)."""
    from sfo_repro.objects.geometry import sample_surface

    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    p, _ = sample_surface(v, f, 2 * settings.d2_pairs, rng)
    d = np.linalg.norm(p[: settings.d2_pairs] - p[settings.d2_pairs:], axis=1)
    h, _ = np.histogram(d, bins=settings.d2_bins, range=(0.0, np.sqrt(3) * 0.1))
    return h / h.sum()


def descriptor_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Half the L1 distance between descriptors (rows), in [0, 1]."""
    return 0.5 * np.abs(np.asarray(a)[..., None, :] - np.asarray(b)[None, ...]).sum(-1)


def mesh_digest(vertices, faces) -> str:
    """SHA-1 of a mesh's vertices (rounded to 1e-9 m) and faces: equal for two
    genomes whose CPPNs give the same voxels (a saturated network fills the
    grid alike), which the D2 descriptor, sampled with each genome's own
    stream, cannot tell apart from near neighbours."""
    import hashlib

    v = np.round(np.asarray(vertices, np.float64), 9) + 0.0  # -0.0 -> 0.0
    return hashlib.sha1(v.tobytes() + np.asarray(faces, np.int64).tobytes()).hexdigest()


def evaluate(genome, genome_config, inputs, seed: int, generation: int, index: int) -> dict | None:
    """One genome's record, or ``None`` if EGAD would drop it (no mesh, or no
    grasp found)."""
    from sfo_repro.objects import cppn, geometry

    try:
        _, mesh = cppn.genome_mesh(genome, genome_config, inputs)
    except cppn.EmptyShapeError:
        return None
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces, np.int64)
    h = geometry.mesh_complexity(v, f)
    d = geometry.egad_difficulty(v, f, mesh_rng(seed, generation, index, 0))
    if d is None:
        return None
    return {
        "key": [generation, index],
        "complexity": h, "complexity_cell": geometry.complexity_level(h),
        "q75": d.q75, "difficulty_score": d.score, "difficulty_cell": d.cell, "n_grasps": d.n_grasps,
        "d2": d2_descriptor(v, f, mesh_rng(seed, generation, index, 1)).tolist(),
        "mesh_digest": mesh_digest(v, f),
        "genome": cppn.genome_to_dict(genome),
        "diversity": 0.0,
    }


_WORKER: dict = {}


def _evaluate_in_worker(args):
    """Pool task: ``(genome dict, seed, generation, index)`` -> record."""
    from sfo_repro.objects import cppn

    if not _WORKER:
        _WORKER["gc"] = cppn.neat_config().genome_config
        _WORKER["inputs"] = cppn.workspace()
    g, seed, gen, i = args
    return evaluate(cppn.genome_from_dict(g, _WORKER["gc"]), _WORKER["gc"], _WORKER["inputs"], seed, gen, i)


def _diversities(desc: np.ndarray, k: int) -> np.ndarray:
    """Mean distance of each row to its ``k`` nearest other rows (1.0 alone)."""
    n = len(desc)
    if n < 2:
        return np.ones(n)
    d = descriptor_distance(desc, desc)
    np.fill_diagonal(d, np.inf)
    d.sort(axis=1)
    kk = min(k, n - 1)
    return d[:, :kk].mean(1)


def update_pool(pool: list[dict], new: list[dict], settings: SearchSettings = SEARCH) -> list[dict]:
    """Steps 2 - 3 of a generation (see the module docstring); returns the
    new pool (records' ``diversity`` updated)."""
    if pool:
        old = np.array([r["d2"] for r in pool])
    for r in new:
        if not pool:
            r["diversity"] = 1.0
        else:
            dist = np.sort(descriptor_distance(np.array([r["d2"]]), old)[0])
            r["diversity"] = float(dist[: settings.neighbours].mean())
    cells: dict[tuple, list[dict]] = {}
    for r in pool:
        cells.setdefault((r["complexity_cell"], r["difficulty_cell"]), []).append(r)
    seen = {r["mesh_digest"] for r in pool if r.get("mesh_digest")}
    for r in new:
        if not r["diversity"] > settings.div_threshold:
            continue
        digest = r.get("mesh_digest")
        if digest is not None and digest in seen:
            continue  # the very mesh of a pool member, or of one admitted just before: not a new shape
        if digest is not None:
            seen.add(digest)
        c = (r["complexity_cell"], r["difficulty_cell"])
        if c not in cells:
            cells[c] = [r]
        elif r["diversity"] >= min(m["diversity"] for m in cells[c]):
            cells[c].append(r)
    members = [r for ms in cells.values() for r in ms]
    while True:
        div = _diversities(np.array([r["d2"] for r in members]), settings.neighbours)
        for r, x in zip(members, div):
            r["diversity"] = float(x)
        full = [c for c, ms in cells.items() if len(ms) > settings.cell_size]
        if not full:
            break
        c = min(full, key=lambda c: min(m["diversity"] for m in cells[c]))
        drop = min(cells[c], key=lambda m: (m["diversity"], m["key"]))
        cells[c].remove(drop)
        members.remove(drop)
    return sorted(members, key=lambda r: (r["complexity_cell"], r["difficulty_cell"], -r["diversity"], r["key"]))


# ----------------------------------------------------------------------------
# the loop
# ----------------------------------------------------------------------------


def _seed_python_random(seed: int, generation: int) -> None:
    """Seed :mod:`random` for ``generation`` (-1 = the initial population)."""
    state = np.random.SeedSequence(entropy=seed, spawn_key=(generation + 1, 7)).generate_state(2)
    random.seed(int(state[0]) << 32 | int(state[1]))


def _write_json(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh)
        os.chmod(tmp, 0o644)  # mkstemp makes it owner-only; this is a data file
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _fresh_state(seed: int, cfg, pop_size: int) -> dict:
    import neat

    from sfo_repro.objects import cppn

    gc = cfg.genome_config
    gc.innovation_tracker = neat.InnovationTracker()
    _seed_python_random(seed, -1)
    pop = []
    for key in range(pop_size):
        g = neat.DefaultGenome(key)
        g.configure_new(gc)
        pop.append(cppn.genome_to_dict(g))
    return {"seed": seed, "pop_size": pop_size, "generation": 0, "next_key": pop_size, "innovation": gc.innovation_tracker.global_counter,
            "next_node": _next_node(pop, gc), "pool": [], "population": pop, "fitness": [0.0] * len(pop), "history": []}


def _next_node(genomes: list[dict], gc) -> int:
    return max([gc.num_outputs] + [k + 1 for g in genomes for k, *_ in g["nodes"]])


def run_search(out: Path, generations: int, seed: int = EGAD_SEED, progress: bool = True,
               settings: SearchSettings = SEARCH, pop_size: int | None = None, workers: int = 1) -> dict:
    """Run (or resume) the search until ``generations`` generations are done.

    out : checkpoint file (JSON). If it exists and has the same seed, the
        search resumes from it; ``generations`` counts from generation 0.
    pop_size : genomes per generation (default: the config's 100, EGAD's;
        smaller only for tests).
    workers : processes evaluating meshes (each genome's record depends
        only on its own random streams, so the result does not depend on it).
    Returns the final state (what the checkpoint holds).
    """
    from itertools import count

    import neat

    from sfo_repro.objects import cppn

    out = Path(out)
    cfg = cppn.neat_config()
    gc = cfg.genome_config
    if out.exists():
        state = json.loads(out.read_text())
        if state["seed"] != seed:
            from sfo_repro.errors import UserInputError

            raise UserInputError(f"{out} holds a search with seed {state['seed']}, not {seed}; choose another --out")
    else:
        state = _fresh_state(seed, cfg, cfg.pop_size if pop_size is None else int(pop_size))
        _write_json(out, state)
    inputs = cppn.workspace()
    pool_ = None
    if workers > 1:
        import multiprocessing as mp

        pool_ = mp.get_context("fork").Pool(workers)
    bar = None
    if progress:
        from sfo_repro.progress import tqdm

        bar = tqdm(total=generations, initial=min(state["generation"], generations), desc="egad search",
                   unit="gen", file=sys.stderr)
    while state["generation"] < generations:
        gen = state["generation"]
        t0 = time.perf_counter()
        genomes = [cppn.genome_from_dict(g, gc) for g in state["population"]]
        fitness = []
        if pool_ is None:
            recs = [evaluate(g, gc, inputs, seed, gen, i) for i, g in enumerate(genomes)]
        else:
            recs = pool_.map(_evaluate_in_worker, [(g, seed, gen, i) for i, g in enumerate(state["population"])],
                             chunksize=1)
        new = [r for r in recs if r is not None]
        pool = update_pool(state["pool"], new, settings)
        in_pool = {tuple(r["key"]): r["diversity"] for r in pool}
        div_new = {tuple(r["key"]): r["diversity"] for r in new}
        for i in range(len(genomes)):
            fitness.append(in_pool.get((gen, i), div_new.get((gen, i), 0.0)))
        # reproduction (EGAD's MAPReproduction)
        tracker = neat.InnovationTracker(state["innovation"])
        gc.innovation_tracker = tracker
        gc.node_indexer = count(max(state["next_node"], _next_node(state["population"], gc),
                                    _next_node([r["genome"] for r in pool], gc)))
        _seed_python_random(seed, gen)
        parents = []
        for r in pool:
            g = cppn.genome_from_dict(r["genome"], gc)
            g.fitness = r["diversity"]
            parents.append(g)
        for g, fit in zip(genomes, fitness):
            g.fitness = fit
            parents.append(g)
        children = []
        key = state["next_key"]
        for _ in range(state.get("pop_size", cfg.pop_size)):
            p1 = random.choice(parents)
            p2 = random.choice(parents) if random.random() > 0.5 else p1
            child = neat.DefaultGenome(key)
            key += 1
            child.configure_crossover(p1, p2, gc)
            child.mutate(gc)
            children.append(cppn.genome_to_dict(child))
        dt = time.perf_counter() - t0
        hardest = sum(1 for r in pool if r["difficulty_cell"] == 0)
        state.update(generation=gen + 1, next_key=key, innovation=tracker.global_counter,
                     next_node=next(gc.node_indexer), pool=pool, population=children)
        state["history"].append({"generation": gen, "seconds": dt, "meshes": len(new), "pool": len(pool),
                                 "cells": len({(r["complexity_cell"], r["difficulty_cell"]) for r in pool}),
                                 "hardest_row": hardest})
        _write_json(out, state)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(pool=len(pool), hardest_row=hardest, refresh=False)
    if bar is not None:
        bar.close()
    if pool_ is not None:
        pool_.close()
        pool_.join()
    return state


def select_objects(pool: list[dict], settings: SearchSettings = SEARCH) -> tuple[list[dict], dict]:
    """The paper's choice: for each complexity cell, the ``cell_size`` (4)
    meshes of the highest-difficulty row (difficulty cell 0); a cell of that
    row holding fewer is topped up from the next-hardest rows of the same
    complexity (hardest first, then most diverse).

    Returns ``(records in complexity order, shortfall)``; ``shortfall`` maps
    each complexity cell whose 4 did not all come from row 0 to
    ``{"row0": n, "taken": m}`` (m < 4 if the whole column held fewer).
    """
    chosen, short = [], {}
    for c in range(settings.complexity_dims):
        col = sorted((r for r in pool if r["complexity_cell"] == c),
                     key=lambda r: (r["difficulty_cell"], -r["diversity"], r["key"]))
        take = col[: settings.cell_size]
        row0 = sum(1 for r in take if r["difficulty_cell"] == 0)
        if row0 < settings.cell_size:
            short[c] = {"row0": row0, "taken": len(take)}
        chosen.extend(take)
    return chosen, short


def genome_file_record(state: dict, chosen: list[dict], short: dict, settings: SearchSettings = SEARCH) -> dict:
    """The shipped JSON (``data/egad_genomes.json``): the chosen genomes,
    their search-time measures, and how the search went."""
    hist = state["history"]
    return {
        "about": "EGAD-method objects (sfo_repro.objects.evolve): 4 per complexity cell from the hardest "
                 "difficulty row of a MAP-Elites search over NEAT-evolved CPPNs",
        "seed": state["seed"], "generations": state["generation"], "settings": asdict(settings),
        "search_seconds": float(sum(h["seconds"] for h in hist)),
        "pool_size": len(state["pool"]),
        "cells_filled": len({(r["complexity_cell"], r["difficulty_cell"]) for r in state["pool"]}),
        "hardest_row_filled": sorted({r["complexity_cell"] for r in state["pool"] if r["difficulty_cell"] == 0}),
        "shortfall": {str(k): v for k, v in short.items()},
        "objects": [{k: r[k] for k in ("key", "complexity", "complexity_cell", "q75", "difficulty_score",
                                       "difficulty_cell", "n_grasps", "diversity", "genome")} for r in chosen],
    }
