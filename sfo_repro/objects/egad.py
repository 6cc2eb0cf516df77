"""The ``egad`` set: 100 objects made with EGAD's method, rebuilt from the
shipped genomes in seconds.

The genomes (``data/egad_genomes.json``) come from our run of EGAD's search
(:mod:`sfo_repro.objects.evolve`: NEAT-evolved CPPNs, MAP-Elites over the
25 x 25 grid of complexity x difficulty): for every complexity cell the 4
meshes of the highest-difficulty row, as the paper chose them (topped up from
the next-hardest rows where that row held fewer; the file's ``shortfall``
says where). Building the set never re-evolves: each genome is queried on
EGAD's 25^3 grid and meshed (:func:`sfo_repro.objects.cppn.genome_mesh`).

Each object:

* ``vertices, faces`` = the EGAD mesh itself: one connected, watertight
  mesh, generated at EGAD's 0.1 m and sized for the ``egad`` environment's
  0.05 m Dex-Net jaw by EGAD's ``prepare_meshes`` rule
  (:func:`sfo_repro.objects.cppn.prepare_for_gripper`; the shape itself is
  unmodified), origin at its centre of mass. It is what ``objects export``
  writes and what the simulator's outcome model and failure coding use;
  complexity and difficulty were computed on exactly it.
* ``parts`` = its convex decomposition for the physics engine and the
  camera (:func:`convex_parts`): the solid voxels split into compact
  clusters (k-means), each part the convex hull of the mesh vertices
  nearest that cluster plus the cluster's voxel centres.
* ``complexity_level`` = EGAD complexity cell; ``difficulty`` = the
  75th-percentile Ferrari-Canny quality q75 (lower = harder);
  ``extra`` holds ``complexity`` (bits, recomputed at build),
  ``difficulty_score`` (0 - 100), ``difficulty_cell`` (0 = hardest row),
  ``n_grasps``, ``search_key`` ``[generation, index]`` (the difficulty's
  random stream, :func:`sfo_repro.objects.evolve.mesh_rng`) and
  ``diversity``.
* mass = mesh volume x a density drawn from
  :data:`~sfo_repro.objects.toolkit.PHYSICAL`'s range; friction 0.5, the
  Ferrari-Canny metric's (EGAD's Dex-Net settings), so simulated contacts
  match the measure.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sfo_repro.objects import geometry
from sfo_repro.objects.evolve import EGAD_SEED as SEARCH_SEED
from sfo_repro.objects.model import ObjectModel, ObjectSet
from sfo_repro.objects.toolkit import PHYSICAL, make_set, object_rng

#: Seed of the set's own draws (density, decomposition): EGAD's arXiv number.
EGAD_SEED = 2003_01314

#: The shipped genomes.
GENOMES_PATH = Path(__file__).with_name("data") / "egad_genomes.json"


@dataclass(frozen=True)
class EgadSetSettings:
    """Decomposition and physical constants of the ``egad`` set.

    voxels_per_part : the solid voxels are split into ``ceil(n / 300)``
        clusters, clipped to ``1 .. max_parts``: about 300 voxels (a 1.2 mm^3
        x 300 = 2 cm^3 blob of 6-7 voxels a side) per convex part, small
        enough that a part's hull spans at most a concavity of ~2 cm, few
        enough (at most 12, the ``sfo`` set's blobs have up to 16) that
        the physics stays cheap.
    kmeans_iterations : Lloyd iterations of the clustering.
    friction : the Ferrari-Canny metric's mu (0.5).
    """

    voxels_per_part: int = 300
    max_parts: int = 12
    kmeans_iterations: int = 20
    friction: float = geometry.DEXNET.mu


EGAD = EgadSetSettings()


def read_genomes(path: Path = GENOMES_PATH) -> dict:
    """The shipped genome file (see :func:`sfo_repro.objects.evolve.genome_file_record`)."""
    return json.loads(Path(path).read_text())


def genome_file_digest(path: Path = GENOMES_PATH) -> str:
    """First 12 hex digits of the SHA-256 of the genome file and the NEAT
    config (what the set is built from)."""
    import hashlib

    h = hashlib.sha256(Path(path).read_bytes())
    h.update((Path(__file__).with_name("data") / "egad_neat_config.ini").read_bytes())
    return h.hexdigest()[:12]


def convex_parts(mesh, vox: np.ndarray, rng: np.random.Generator, settings: EgadSetSettings = EGAD) -> list:
    """Convex decomposition of a CPPN mesh from its processed voxels.

    The solid voxels' centres (mapped into the mesh frame with the scale and
    shift :func:`~sfo_repro.objects.cppn.voxels_to_mesh` applied) are
    clustered with k-means (``k = clip(ceil(n / voxels_per_part), 1,
    max_parts)``, k-means++ start from ``rng``); each mesh vertex joins the
    cluster of its nearest voxel centre; part ``j`` is the convex hull of
    cluster ``j``'s vertices and voxel centres. Degenerate hulls are
    dropped. Returns ``[(vertices, faces)]``.
    """
    from scipy.cluster.vq import kmeans2
    from scipy.spatial import cKDTree

    scale, shift = mesh.metadata["voxel_to_mesh"]
    idx = np.argwhere(vox).astype(np.float64)
    centres = idx * scale + shift
    k = int(np.clip(int(np.ceil(len(centres) / settings.voxels_per_part)), 1, settings.max_parts))
    if k == 1:
        labels = np.zeros(len(centres), np.int64)
    else:
        _, labels = kmeans2(centres, k, iter=settings.kmeans_iterations, minit="++", seed=rng)
    verts = np.asarray(mesh.vertices, np.float64)
    _, nearest = cKDTree(centres).query(verts)
    vlab = labels[nearest]
    parts = []
    for j in range(k):
        pts = np.r_[verts[vlab == j], centres[labels == j]]
        if len(pts) < 4:
            continue
        try:
            parts.append(geometry.convex_part(pts))
        except geometry.DegeneratePartError:
            continue
    if not parts:
        parts = [geometry.convex_part(verts)]
    return parts


def build_egad_object(index: int, record: dict, genome_config=None, inputs=None, search_seed: int | None = None) -> ObjectModel:
    """Object ``index`` of the set from its genome-file record."""
    from sfo_repro.objects import cppn

    if genome_config is None:
        genome_config = cppn.neat_config().genome_config
    genome = cppn.genome_from_dict(record["genome"], genome_config)
    vox, mesh = cppn.genome_mesh(genome, genome_config, inputs)
    v = np.ascontiguousarray(mesh.vertices, np.float64)
    f = np.ascontiguousarray(mesh.faces, np.int64)
    rng = object_rng(EGAD_SEED, index)
    parts = convex_parts(mesh, vox, rng)
    density = float(rng.uniform(*PHYSICAL.density_range))
    volume = float(mesh.volume)
    h = geometry.mesh_complexity(v, f)
    return ObjectModel(
        id=index, name=f"egad-{index:03d}", source=f"egad-cppn:gen{record['key'][0]:04d}-{record['key'][1]:03d}",
        parts=tuple(parts), vertices=v, faces=f,
        mass=float(np.clip(volume * density, *PHYSICAL.mass_range)), friction=EGAD.friction,
        complexity_level=int(record["complexity_cell"]), difficulty=float(record["q75"]),
        extra={"complexity": h, "search_complexity": float(record["complexity"]),
               "difficulty_score": int(record["difficulty_score"]), "difficulty_cell": int(record["difficulty_cell"]),
               "n_grasps": int(record["n_grasps"]), "search_key": [int(x) for x in record["key"]],
               "search_seed": int(search_seed if search_seed is not None else SEARCH_SEED),
               "diversity": float(record["diversity"]), "voxels": int(vox.sum()),
               "volume_m3": volume, "density": density, "surface": "mesh"},
    )


def build_egad_set(progress: bool = False, path: Path = GENOMES_PATH) -> ObjectSet:
    """Build the ``egad`` set from the shipped genomes (no search)."""
    from sfo_repro.objects import cppn

    data = read_genomes(path)
    gc = cppn.neat_config().genome_config
    inputs = cppn.workspace()
    records = data["objects"]
    it = enumerate(records)
    if progress:
        from sfo_repro.progress import tqdm

        it = tqdm(it, total=len(records), desc="egad from genomes", unit="obj", file=sys.stderr)
    return make_set("egad", [build_egad_object(i, r, gc, inputs, data["seed"]) for i, r in it])


def recompute_measures(obj: ObjectModel) -> tuple[float, geometry.Difficulty | None]:
    """EGAD complexity (bits) and difficulty of an object's mesh, the
    difficulty with the random stream the search used for it."""
    from sfo_repro.objects.evolve import mesh_rng

    gen, idx = obj.extra["search_key"]
    h = geometry.mesh_complexity(obj.vertices, obj.faces)
    d = geometry.egad_difficulty(obj.vertices, obj.faces, mesh_rng(obj.extra["search_seed"], gen, idx, 0))
    return h, d
