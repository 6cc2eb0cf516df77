"""The ``physical`` environment's 12 objects, and the procedure that chose them.

The paper chose its physical set of 12 SFOs "due to the Markov policy's low
average reliability (27 %)": six that fail by gripper type (porous, suction
fails) and six by gripper placement, each graspable by the other gripper.
:func:`~sfo_repro.studies.select_set.select_physical_set` makes the same choice among candidate objects of
the ``sfo`` set, by Markov's reliability alone, on calibration heaps of their
own root seed (:data:`SELECTION_SEED`), before any other policy sees them;
the result ships as ``physical_set.json`` beside this module and
:func:`load_physical_set` reads it (the simulator's coding takes its ids from
there).

The procedure (also in environment.md, "Physical emulation"):

1. Candidates: batches of ``pool`` objects per role, consecutive slices of
   one permutation of the object set (stream ``selection/pool`` of trial 0). Porous candidates are
   coded porous; placement candidates get both grippers' placement patches
   (root seed ``patch_seed``, the default evaluation's).
2. Heaps: ``rounds`` rounds; in each, each role's candidates are shuffled
   (stream ``selection/round`` of trial ``batch * rounds + round``) and cut into groups of
   ``per_role``; heap ``k`` of a round holds porous group ``k`` and
   placement group ``k``. Heap ``i`` (over all rounds) is dropped from
   streams ``heap`` / ``coding`` of trial ``i`` under :data:`SELECTION_SEED`
   and cleared by Markov in the ``physical`` world.
3. Per candidate: Markov's attempts whose target it was and successes.
   Each heap is also cleared, from the same settled state, by Markov with
   the jaw alone (:func:`~sfo_repro.studies.select_set.other_gripper_env`): its successes on a candidate
   say whether the other gripper can grasp it.
4. Eligible: graspable by the other gripper -- the jaw-alone run picked it
   at least once (a placement candidate: either run did). Batches are calibrated until each role
   has ``per_role`` eligible candidates (at most ``max_batches``). Per role
   the ``per_role`` eligible candidates with the lowest reliability
   (successes / attempts) are chosen; ties go to more attempts, then the
   lower id.

This module holds the rule and the shipped result and imports no simulator
(the simulator's coding reads it); the procedure that runs the simulator
and the Markov policy on the calibration heaps is
:mod:`sfo_repro.studies.select_set`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sfo_repro.errors import UserInputError

#: Root seed of the calibration heaps (evaluation runs and the example data use 0).
SELECTION_SEED = 1515

#: The shipped result.
SHIPPED = Path(__file__).with_name("physical_set.json")

#: Roles, in drop order: gripper-type (porous) SFOs first, then placement SFOs.
ROLES = ("porous", "placement")


@dataclass(frozen=True)
class SelectionSettings:
    """Constants of the selection procedure (module docstring).

    seed : root seed of the calibration heaps and of the candidate draw.
    pool : candidates per role.
    rounds : times each candidate appears in a calibration heap.
    per_role : objects chosen per role (6 + 6 = the paper's 12).
    patch_seed : root seed of the placement patches (the default evaluation's 0).
    object_set : where candidates come from.
    max_failures : rule (c) of a calibration trial.
    max_batches : candidates are calibrated in batches of ``pool`` per role
        until each role has ``per_role`` eligible ones; at most this many.
    """

    seed: int = SELECTION_SEED
    pool: int = 24
    rounds: int = 2
    per_role: int = 6
    patch_seed: int = 0
    object_set: str = "sfo"
    max_failures: int = 20
    max_batches: int = 5

    def __post_init__(self):
        if self.per_role < 1 or self.pool < self.per_role or self.pool % self.per_role:
            raise UserInputError(f"the pool ({self.pool}) must be a positive multiple of per_role ({self.per_role})")
        if self.rounds < 1 or self.max_batches < 1:
            raise UserInputError(f"rounds and max_batches must be >= 1, got {self.rounds}, {self.max_batches}")
        if self.seed < 0 or self.patch_seed < 0:
            raise UserInputError("seeds must be >= 0")


@dataclass(frozen=True)
class CandidateStats:
    """Markov's record on one candidate over the calibration heaps."""

    object_id: int
    role: str
    heaps: int
    attempts: int
    successes: int
    successes_by_gripper: dict[str, int] = field(default_factory=dict)
    other_attempts: int = 0
    other_successes: int = 0

    @property
    def reliability(self) -> float:
        """Markov's successes / attempts on it (NaN when Markov never aimed at it)."""
        return self.successes / self.attempts if self.attempts else float("nan")

    @property
    def eligible(self) -> bool:
        """Graspable by the other gripper: Markov with the jaw alone picked it
        at least once (a placement candidate: picked at least once by either run)."""
        if self.role == "porous":
            return self.other_successes > 0
        return self.other_successes + self.successes > 0


@dataclass(frozen=True)
class PhysicalSet:
    """The 12 objects of the ``physical`` environment.

    object_ids : set ids in drop order (porous ones first).
    porous_ids : the gripper-type SFOs (suction fails on them).
    procedure : how they were chosen (settings, planner commit, counts), as stored.
    """

    object_ids: tuple[int, ...]
    porous_ids: frozenset[int]
    procedure: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if len(set(self.object_ids)) != len(self.object_ids) or not self.porous_ids <= set(self.object_ids):
            raise ValueError("object ids must be distinct and include the porous ids")


def load_physical_set(path: Path | str = SHIPPED) -> PhysicalSet:
    """The shipped (or a given) selection result."""
    d = json.loads(Path(path).read_text())
    return PhysicalSet(tuple(int(i) for i in d["object_ids"]), frozenset(int(i) for i in d["porous_ids"]),
                       d.get("procedure", {}))


def candidate_pool(settings: SelectionSettings, n_available: int, batch: int = 0) -> dict[str, tuple[int, ...]]:
    """Candidate ids per role of batch ``batch``: consecutive slices of one
    permutation of the object set (stream ``selection/pool``), so no object is
    a candidate twice."""
    from sfo_repro.rng import trial_rng

    need = settings.pool * len(ROLES)
    if n_available < need * (batch + 1):
        raise UserInputError(f"the object set has {n_available} objects, {batch + 1} batches need {need * (batch + 1)}")
    ids = trial_rng(settings.seed, 0, "selection/pool").permutation(n_available)[batch * need:(batch + 1) * need]
    return {role: tuple(int(i) for i in ids[k * settings.pool:(k + 1) * settings.pool]) for k, role in enumerate(ROLES)}


def calibration_heaps(settings: SelectionSettings, pool: dict[str, Sequence[int]], batch: int = 0) -> list[dict[str, tuple[int, ...]]]:
    """The objects of each calibration heap of a batch, per role (module docstring, step 2)."""
    from sfo_repro.rng import trial_rng

    heaps = []
    k = settings.per_role
    for r in range(settings.rounds):
        rng = trial_rng(settings.seed, batch * settings.rounds + r, "selection/round")
        shuffled = {role: [int(i) for i in rng.permutation(np.asarray(pool[role]))] for role in ROLES}
        for g in range(settings.pool // k):
            heaps.append({role: tuple(shuffled[role][g * k:(g + 1) * k]) for role in ROLES})
    return heaps


def choose(stats: Sequence[CandidateStats], per_role: int) -> dict[str, tuple[int, ...]]:
    """The rule (module docstring, step 4): per role, the ``per_role``
    eligible candidates of lowest Markov reliability (ties: more attempts,
    then lower id; a candidate Markov never aimed at comes last)."""
    out = {}
    for role in ROLES:
        ok = sorted((c for c in stats if c.role == role and c.eligible),
                    key=lambda c: (c.attempts == 0, c.reliability if c.attempts else 0.0, -c.attempts, c.object_id))
        if len(ok) < per_role:
            raise UserInputError(
                f"only {len(ok)} {role} candidates were graspable by the other gripper; the rule needs {per_role} "
                "(enlarge the pool, the rounds or the batches)")
        out[role] = tuple(c.object_id for c in ok[:per_role])
    return out


def _stats(counts: dict, role_of: dict) -> list[CandidateStats]:
    return [CandidateStats(oid, role_of[oid], c["heaps"], c["attempts"], c["successes"],
                           dict(sorted(c["by_gripper"].items())), c["other_attempts"], c["other_successes"])
            for oid, c in sorted(counts.items())]


def save_physical_set(result: PhysicalSet, path: Path | str) -> None:
    """Write a selection result as JSON (atomically)."""
    from sfo_repro.paths import atomic_write_text

    d = {"object_ids": list(result.object_ids), "porous_ids": sorted(result.porous_ids), "procedure": result.procedure}
    atomic_write_text(Path(path), json.dumps(d, indent=1, sort_keys=True) + "\n")
