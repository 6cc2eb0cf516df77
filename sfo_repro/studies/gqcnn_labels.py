"""Robust labels for the grasp-quality network, Dex-Net's way, in our simulator.

What is labelled
----------------
Heaps of the ``plain`` environment only (uncoded sfo objects; never an EGAD
object, never a coded one) under the root seed :data:`GQCNN_SEED`, which no
evaluation uses (evaluations use 0, 1, 3, 5, 7, 21; the calibration
7 340 033, the physical set's selection 1515). Markov with the analytic
ranking visits the heap states, as in the calibration
(:mod:`sfo_repro.studies.calibrate`). At each new heap state the planner's
analytic search is asked, with the segments the agent planned with, for its
``pool`` (30, :class:`GqcnnSettings`) best candidates per gripper -- the
grasps the network will rank at planning time --
and each is labelled without changing the world.
:func:`check_training_source` refuses any other environment or an evaluation
seed, and :class:`GraspSamples` records the object set and seed it came from.

The robust label (Dex-Net's robust metric, ``test/config.yaml`` of
BerkeleyAutomation/dex-net)
----------------------------------------------------------------------------
``robust`` = the mean success of the world's own outcome
(:func:`sfo_repro.sim.outcome.evaluate`) over ``K`` = 25 perturbed copies of
the grasp (Dex-Net's 25 samples); positive when ``robust > 0.5`` (the
threshold of gqcnn's ``train_dex-net_4.0_pj.yaml``). One perturbation draws:

* grasp pose: translation N(0, 5 mm) per axis, rotation vector N(0, 0.001 rad)
  per axis (Dex-Net's ``sigma_grasp_trans`` / ``sigma_grasp_rot``);
* object pose: translation N(0, 10 mm) per axis, rotation vector N(0, 0.01
  rad) per axis (``sigma_obj_trans`` / ``sigma_obj_rot``). Our objects lie
  in a heap and cannot be moved alone without interpenetrating their
  neighbours, so the object's perturbation is applied to the grasp
  *relative to the world* (inverse translation and rotation about the grasp
  point). This moves the grasp relative to the neighbours too, which Dex-Net's
  single-object metric never sees; the rotation's pivot (grasp point instead
  of the object's centre) changes the translation by at most 0.01 rad x 5 cm
  = 0.5 mm against the 10 mm spread;
* friction: the world's outcome reads each object's Coulomb coefficient
  (``ObjectModel.friction`` through ``SimSettings.object_friction``), so it is
  a parameter here: mu ~ N(0.5, 0.1) with 0.1 a *variance* (sigma ~ 0.32), as
  dex-net's ``ParamsGaussianRV`` hands the config's 0.1 to
  ``scipy.stats.multivariate_normal`` as the covariance, floored at 0 and then
  at the world's own least friction (0.05, ``MIN_OBJECT_FRICTION``). It
  replaces the object's hidden coefficient in the label (Dex-Net's labels
  do not know an object's friction either). Only the jaw reads friction.

The world's label
-----------------
Each candidate is also executed ``world_draws`` (4) times as the world
executes a grasp (:meth:`Simulator.perturb`: 2 mm, 2 deg; the object's own
friction): ``world_successes`` is what the held-out AUC is measured against
(the numbers the simulator's trials would produce), never a training target.

Each sample records the network's inputs (:func:`sfo_repro.planner.gqcnn.grasp_inputs`:
the depth crop centred on the grasp, rotated to the closing axis for jaws,
relative to the grasp depth; the grasp depth; the approach angle or the
opening), the gripper kind and name, the analytic quality, the heap (trial)
index and both labels.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from sfo_repro.planner.gqcnn import SCALARS, GqcnnSettings

#: Root seed of the training heaps (a new constant; no evaluation uses it).
GQCNN_SEED = 5_242_883
#: Root seed of the held-out ``plain`` heaps the training report scores
#: (neither trained on nor an evaluation seed of the paper's tables).
GQCNN_HELDOUT_SEED = 5_242_889
#: The only environment labels for training may come from.
GQCNN_ENV = "plain"
#: Root seeds that evaluations use (tables, studies, the calibration, the selection).
EVALUATION_SEEDS = frozenset({0, 1, 3, 5, 7, 21})
OTHER_STUDY_SEEDS = frozenset({7_340_033, 1515})


@dataclass(frozen=True)
class RobustSpreads:
    """Dex-Net's robust-metric spreads (``test/config.yaml``), SI units.

    samples : perturbations per grasp (K).
    grasp_trans, grasp_rot : metres, radians per axis.
    obj_trans, obj_rot : metres, radians per axis (applied relative, see the
        module docstring).
    friction_mean, friction_var : the friction draw's mean and *variance*.
    threshold : a grasp is positive when its robust success exceeds this.
    """

    samples: int = 25
    grasp_trans: float = 0.005
    grasp_rot: float = 0.001
    obj_trans: float = 0.010
    obj_rot: float = 0.01
    friction_mean: float = 0.5
    friction_var: float = 0.1
    threshold: float = 0.5


def check_training_source(env_name: str, seed: int) -> None:
    """Raise ValueError unless labels for training may come from ``env_name``
    heaps of root ``seed``: ``plain`` (uncoded sfo objects) and a seed no
    evaluation or other study uses."""
    from sfo_repro.environments import get_env

    env = get_env(env_name)
    if env_name != GQCNN_ENV or env.object_set != "sfo" or env.coding != "none":
        raise ValueError(f"training labels come from {GQCNN_ENV!r} only (uncoded sfo objects), not {env_name!r}")
    if seed in EVALUATION_SEEDS or seed in OTHER_STUDY_SEEDS:
        raise ValueError(f"seed {seed} is an evaluation or study seed; training uses its own (default {GQCNN_SEED})")


@dataclass(frozen=True, eq=False)
class GraspSamples:
    """Labelled grasps of one gripper kind.

    crops : (n, 1, S, S) float32 network images.  scalars : (n, k) float64 raw.
    robust : (n,) float64 mean success under the robust perturbations (NaN
        when not computed).  world_successes : (n,) int successes in
        ``world_draws`` executions with the world's noise.
    analytic : (n,) float64 the planner's analytic quality.
    heap : (n,) int trial index.  state : (n,) int heap state within the
        trial (0 = as generated).  gripper : (n,) str gripper names.
    meta : env, object set, seed, draws, spreads.
    """

    crops: np.ndarray
    scalars: np.ndarray
    robust: np.ndarray
    world_successes: np.ndarray
    analytic: np.ndarray
    heap: np.ndarray
    state: np.ndarray
    gripper: np.ndarray
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.robust)

    @property
    def label(self) -> np.ndarray:
        """(n,) bool robust label: ``robust > threshold``."""
        return self.robust > self.meta["spreads"]["threshold"]


class _FrictionScene:
    """The world as the outcome model reads it, with every object's friction
    replaced by ``mu`` (geometry, poses and everything else the world's)."""

    def __init__(self, sim, mu: float):
        self._sim = sim
        self._mu = mu

    def model(self, slot):
        return dataclasses.replace(self._sim.model(slot), friction=self._mu)

    def __getattr__(self, name):
        return getattr(self._sim, name)


def world_successes(sim, grasp, gripper, rng: np.random.Generator, draws: int) -> int:
    """Successes of ``draws`` executions of ``grasp`` as the world executes
    it (:meth:`Simulator.perturb`, then :func:`~sfo_repro.sim.outcome.evaluate`),
    without changing the world: the label of :func:`collect` and the
    executions of :mod:`sfo_repro.studies.ceiling`. Draws 6 numbers per
    execution from ``rng``, in order."""
    from sfo_repro.sim.outcome import evaluate

    return sum(bool(evaluate(sim, sim.perturb(grasp, rng), gripper).success) for _ in range(draws))


def robust_perturb(grasp, spreads: RobustSpreads, rng: np.random.Generator):
    """``(perturbed grasp, friction)``: one draw of Dex-Net's robust spreads
    (see the module docstring). Always draws 13 numbers."""
    from sfo_repro.sim.outcome import rotate

    dg = rng.normal(0.0, spreads.grasp_trans, 3)
    rg = rng.normal(0.0, spreads.grasp_rot, 3)
    do = rng.normal(0.0, spreads.obj_trans, 3)
    ro = rng.normal(0.0, spreads.obj_rot, 3)
    mu = max(float(rng.normal(spreads.friction_mean, np.sqrt(spreads.friction_var))), 0.0)
    # the object moved by (do, ro) is the grasp moved by the inverse, about the grasp point
    rv = rg - ro
    pos = np.asarray(grasp.position, np.float64) + dg - do
    app = rotate(rv, np.asarray(grasp.approach, np.float64))
    axis = None if grasp.axis is None else tuple(float(x) for x in rotate(rv, np.asarray(grasp.axis, np.float64)))
    g = dataclasses.replace(grasp, position=tuple(float(x) for x in pos), approach=tuple(float(x) for x in app),
                            axis=axis)
    return g, mu


def collect(n_heaps: int, *, seed: int, env_name: str = GQCNN_ENV, spreads: RobustSpreads | None = RobustSpreads(),
            world_draws: int = 4, settings: GqcnnSettings = GqcnnSettings(), training: bool = True,
            first_trial: int = 0, progress: bool = True) -> dict[str, GraspSamples]:
    """Labelled grasps per gripper kind from heaps ``first_trial ..
    first_trial + n_heaps - 1`` of root ``seed`` in ``env_name``.

    spreads : the robust label's spreads, or None for no robust label (the
        held-out and EGAD evaluation sets need only the world's label).
    training : True (labels a network will be trained on):
        :func:`check_training_source` must accept ``env_name`` and ``seed``.
        False: an evaluation set (any environment, e.g. EGAD).
    """
    from sfo_repro.progress import tqdm

    from sfo_repro.agent import Agent, run_episode
    from sfo_repro.episode import Episode
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.perception import make_perception
    from sfo_repro.planner import plan
    from sfo_repro.planner.gqcnn import grasp_inputs
    from sfo_repro.planner.settings import PlannerSettings
    from sfo_repro.policies import make_policy
    from sfo_repro.rng import trial_rng
    from sfo_repro.run import RunConfig, make_heap
    from sfo_repro.sim import Simulator
    from sfo_repro.sim.outcome import evaluate

    if training:
        check_training_source(env_name, seed)
    planner = dataclasses.replace(PlannerSettings(), ranking="analytic")
    cfg = RunConfig(env=env_name, seed=seed)
    env = cfg.spec
    objects = load_object_set(env.object_set, progress=progress)
    rows: dict[str, dict[str, list]] = {}
    with Simulator() as sim:
        for trial in tqdm(range(first_trial, first_trial + n_heaps), desc=f"labelling {env_name} heaps",
                          unit="heap", disable=not progress):
            heap = make_heap(sim, cfg, trial, objects)
            seen = {"scene": None, "n_state": 0}

            def label(episode, agent, grasp, trial=trial, seen=seen):
                view = episode.view
                scene = view.scene
                if scene is seen["scene"]:
                    return
                seen["scene"] = scene
                state = seen["n_state"]
                seen["n_state"] += 1
                # the segments Markov's agent planned with (the centroid terms read them), so
                # the pool is the one ranking="gqcnn" re-ranks in the same state
                pool = plan(scene, env.grippers, None, segments=view.segments, limit=settings.pool)
                for gi, g in enumerate(env.grippers):
                    cands = pool[g.name]
                    if not cands:
                        continue
                    crops, scalars = grasp_inputs(scene, cands, g, settings)
                    r = rows.setdefault(g.kind, {k: [] for k in ("crops", "scalars", "robust", "world", "analytic",
                                                                 "heap", "state", "gripper")})
                    world_rng = trial_rng(seed, trial, f"gqcnn/world/{state}/{gi}")
                    robust_rng = trial_rng(seed, trial, f"gqcnn/robust/{state}/{gi}")
                    for c in cands:
                        w = world_successes(sim, c, g, world_rng, world_draws)
                        if spreads is not None and spreads.samples > 0:
                            hits = 0
                            for _ in range(spreads.samples):
                                pg, mu = robust_perturb(c, spreads, robust_rng)
                                hits += bool(evaluate(_FrictionScene(sim, mu), pg, g).success)
                            rob = hits / spreads.samples
                        else:
                            rob = float("nan")
                        r["robust"].append(rob)
                        r["world"].append(w)
                        r["analytic"].append(c.quality)
                        r["heap"].append(trial)
                        r["state"].append(state)
                        r["gripper"].append(g.name)
                    r["crops"].append(crops)
                    r["scalars"].append(scalars)

            episode = Episode(sim, env, objects.objects, perception=make_perception("oracle"), planner=planner,
                              max_failures=cfg.max_failures)
            run_episode(episode, Agent(make_policy("markov"), env.grippers), heap, seed=seed, trial=trial,
                        on_act=label)
    meta = {"env": env_name, "object_set": env.object_set, "seed": seed, "first_trial": first_trial,
            "heaps": n_heaps, "world_draws": world_draws, "pool": settings.pool, "training": training,
            "spreads": dataclasses.asdict(spreads) if spreads is not None else {"samples": 0, "threshold": 0.5}}
    out = {}
    S = settings.crop_size
    for kind, r in rows.items():
        out[kind] = GraspSamples(
            crops=np.concatenate(r["crops"]) if r["crops"] else np.zeros((0, 1, S, S), np.float32),
            scalars=np.concatenate(r["scalars"]) if r["scalars"] else np.zeros((0, len(SCALARS[kind]))),
            robust=np.asarray(r["robust"], np.float64), world_successes=np.asarray(r["world"], np.int64),
            analytic=np.asarray(r["analytic"], np.float64), heap=np.asarray(r["heap"], np.int64),
            state=np.asarray(r["state"], np.int64), gripper=np.asarray(r["gripper"], dtype=str), meta=meta)
    return out


def save_samples(path, samples: dict[str, GraspSamples]) -> None:
    """One .npz (no pickle) of every kind's arrays plus the meta as JSON text."""
    import json

    arrays = {}
    for kind, s in samples.items():
        for name in ("crops", "scalars", "robust", "world_successes", "analytic", "heap", "state", "gripper"):
            arrays[f"{kind}.{name}"] = getattr(s, name)
    meta = next(iter(samples.values())).meta if samples else {}
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez_compressed(path, **arrays)


def load_samples(path) -> dict[str, GraspSamples]:
    import json

    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        kinds = sorted({k.split(".")[0] for k in z.files if "." in k})
        return {kind: GraspSamples(crops=z[f"{kind}.crops"], scalars=z[f"{kind}.scalars"], robust=z[f"{kind}.robust"],
                                   world_successes=z[f"{kind}.world_successes"], analytic=z[f"{kind}.analytic"],
                                   heap=z[f"{kind}.heap"],
                                   state=z[f"{kind}.state"] if f"{kind}.state" in z.files else np.full(len(z[f"{kind}.heap"]), -1),
                                   gripper=z[f"{kind}.gripper"], meta=meta)
                for kind in kinds}
