"""The object record shared by the object sets, the simulator and the figures."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """One rigid object.

    id : index of the object within its set (0 .. count-1).
    name : stable human-readable name, e.g. ``"sfo-0042"``.
    source : where the shape comes from, e.g. ``"random_urdfs/042"``,
        ``"trimesh:capsule"``, ``"egad-style:level07"``.
    parts : convex pieces, each ``(vertices (n, 3) float64 metres, faces (m, 3)
        int64)`` in the object frame (origin at the centre of mass). The
        simulator collides exactly these; the camera and the outcome's rays
        see them too, or the mesh below under ``sim.outcome.geometry ==
        "mesh"``.
    vertices, faces : the union of ``parts`` as one mesh (faces index into
        ``vertices``), used for face-level failure coding and for EGAD's
        measures.
    mass : kg.  friction : Coulomb coefficient of the surface.
    complexity_level : EGAD geometric-complexity level 0..24 (None if unscored).
    difficulty : EGAD grasp difficulty, 75th percentile of analytic
        parallel-jaw quality (lower = harder; None if unscored).
    """

    id: int
    name: str
    source: str
    parts: tuple[tuple[np.ndarray, np.ndarray], ...]
    vertices: np.ndarray
    faces: np.ndarray
    mass: float
    friction: float
    complexity_level: int | None = None
    difficulty: float | None = None
    extra: dict = field(default_factory=dict)

    @property
    def extents(self) -> np.ndarray:
        """(3,) float64 axis-aligned size in the object frame, metres."""
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)


@dataclass(frozen=True, eq=False)
class ObjectSet:
    """A named, hashed collection of objects.

    hash : hex SHA-256 over every mesh and property; equal hashes mean equal sets.
    """

    name: str
    objects: tuple[ObjectModel, ...]
    hash: str

    def __len__(self) -> int:
        return len(self.objects)

    def __getitem__(self, i: int) -> ObjectModel:
        return self.objects[i]


def make_object(
    id: int,
    name: str,
    source: str,
    parts: list[tuple[np.ndarray, np.ndarray]],
    mass: float,
    friction: float,
    *,
    complexity_level: int | None = None,
    difficulty: float | None = None,
    extra: dict | None = None,
) -> ObjectModel:
    """Build an :class:`ObjectModel` from convex parts given in any frame.

    The parts are shifted so that the origin is their combined centroid
    (volume-weighted centre of the parts' hulls, uniform density), and the
    union mesh is their concatenation.

    parts : list of ``(vertices (n, 3) float metres, faces (m, 3) int)``,
        each the surface of a convex solid.
    """
    import trimesh

    meshes = [trimesh.Trimesh(np.asarray(v, float), np.asarray(f, np.int64), process=False) for v, f in parts]
    volumes = np.array([max(abs(m.volume), 1e-12) for m in meshes])
    centres = np.array([m.center_mass if abs(m.volume) > 1e-12 else m.vertices.mean(0) for m in meshes])
    com = (volumes[:, None] * centres).sum(0) / volumes.sum()
    shifted = tuple((np.ascontiguousarray(m.vertices - com), np.ascontiguousarray(m.faces, dtype=np.int64)) for m in meshes)
    offsets = np.cumsum([0] + [len(v) for v, _ in shifted[:-1]])
    vertices = np.concatenate([v for v, _ in shifted])
    faces = np.concatenate([f + o for (_, f), o in zip(shifted, offsets)])
    return ObjectModel(
        id=int(id), name=name, source=source, parts=shifted, vertices=vertices, faces=faces,
        mass=float(mass), friction=float(friction), complexity_level=complexity_level,
        difficulty=difficulty, extra=dict(extra or {}),
    )
