"""The learned policy (``learned``): Markov's rule on the planner's predicted
success probabilities, corrected from its own attempts and rewards -- the
future work the paper ends on (Sec. VIII: "learn corrections to the
predicted grasp qualities").

What it sees is what a robot sees: the depth image (through the crops of
:mod:`sfo_repro.crops`), its grippers, the planned grasps with their
predicted quality, and the 0/1 reward of each attempt. Never the
simulator's failure label, the object touched or the SFO coding
(:class:`~sfo_repro.records.Feedback` does not carry them).

The correction of one candidate
-------------------------------
For candidate grasp ``c`` of gripper ``k`` with the planner's quality ``q``
(clipped to ``[EPS, 1 - EPS]``, read as a probability):

1. **Across heaps** (``across``): ``p = sigmoid(logit q + f(x))``, an offset
   of the predicted log-odds by a small network ``f`` (:class:`CorrectionModel`)
   trained on many attempts on the same object set
   (:mod:`sfo_repro.studies.learned`), as the paper proposes. ``x`` is the
   grasp's feature vector (:func:`candidate_features`).
2. **Within the heap** (``within``): ``p' = (a p + sum_i w_i r_i) / (a +
   sum_i w_i)`` over this heap's earlier attempts ``i`` *of the same
   gripper*, reward ``r_i``: a Beta-Bernoulli estimate whose prior is ``p``
   with ``a = prior`` pseudo-attempts, and where an attempt counts by how
   alike its grasp looked, ``w_i = exp((u . u_i - 1) / bandwidth)`` for the
   unit look-alike vectors ``u`` (the centred, normalised crop). A failed
   grasp that looks the same (``u . u_i = 1``) halves a prior of one
   pseudo-attempt; an unrelated one (cosine ~0.3) counts ~1e-3.

The policy then chooses as Markov does (:func:`~sfo_repro.policies.base.best_grasp`
on ``p'``: the highest over all grippers, one coin draw per choice), and
returns the planner's grasp unchanged, so the attempt log's ``quality`` is
the planner's. With both memories off it is Markov exactly.

Features (:func:`candidate_features`)
-------------------------------------
The crop gqcnn's networks read (:data:`~sfo_repro.crops.CROP_SIZE` px, turned
to a jaw's closing axis, depth relative to the grasp in units of
:data:`~sfo_repro.crops.DEPTH_SCALE`, clipped), mean-pooled 2 x 2 to 16 x 16
(256 values); then ``logit q``, the grasp's camera depth (m), the approach's
angle from the optical axis (rad) and the planned opening (m, 0 for
suction); then the gripper as one-hot over the robot's grippers. The
look-alike vector ``u`` is the pooled crop minus its mean, normalised.

Constants left open (environment.md, "Learned policy"): ``prior`` 1
pseudo-attempt and ``bandwidth`` 0.1, fixed before any comparison; the
network's shape is :class:`CorrectionModel`'s.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from sfo_repro.crops import CLIP, CROP_SIZE, DEPTH_SCALE, background_depth, crop_depth, grasp_geometry
from sfo_repro.errors import UserInputError
from sfo_repro.policies.base import Policy, best_grasp
from sfo_repro.records import Feedback, Grasp, StepView

#: Predicted qualities are clipped to [EPS, 1 - EPS] before taking log-odds.
EPS = 1e-3
#: Pooling of the 32-px crop (2 x 2 means: 16 x 16 features).
POOL = 2
POOLED = CROP_SIZE // POOL
#: Scalar features after the crop, in order.
SCALARS = ("logit_q", "grasp_depth", "approach_angle", "width")
#: Weights format; bump when the features or the network change.
LEARNED_FORMAT = 1


@dataclass(frozen=True)
class LearnedSettings:
    """The learned policy's switches and constants (part of the run description).

    within : the within-heap memory (look-alike evidence of this heap's attempts).
    across : the across-heap correction network.
    weights : ``"shipped"`` (``sfo_repro/weights/learned/<env>.npz``, trained by
        ``sfo-repro train-learned``) or the 16-hex digest of weights: written by
        the learning study into the cache (``<cache>/learned/weights/<digest>.npz``),
        or a shipped network's (another environment's: the sensitivity study runs
        ``egad_prisms`` with ``egad``'s).
    prior : pseudo-attempts of the within-heap prior (``a`` above).
    bandwidth : look-alike kernel width (``bandwidth`` above).
    """

    within: bool = True
    across: bool = True
    weights: str = "shipped"
    prior: float = 1.0
    bandwidth: float = 0.1

    def __post_init__(self):
        if not self.prior > 0:
            raise UserInputError(f"policy.learned.prior must be > 0 pseudo-attempts, got {self.prior!r}")
        if not self.bandwidth > 0:
            raise UserInputError(f"policy.learned.bandwidth must be > 0, got {self.bandwidth!r}")
        if self.weights != "shipped" and not (len(self.weights) == 16 and all(c in "0123456789abcdef" for c in self.weights)):
            raise UserInputError(f"policy.learned.weights must be 'shipped' or a 16-hex weights digest, got {self.weights!r}")


# -------------------------------------------------------------------- features


def logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(np.asarray(p, np.float64), EPS, 1.0 - EPS)
    return np.log(p) - np.log1p(-p)


def sigmoid(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.asarray(z, np.float64)))


def grasp_features(depth: np.ndarray, fill: float, centre, angle: float, grasp_depth: float, *, quality: float,
                   approach_angle: float, width: float, gripper: int, n_grippers: int) -> tuple[np.ndarray, np.ndarray]:
    """``(x, u)`` of one grasp given in image terms (see the module docstring):
    ``depth`` (H, W) metres (NaN: missing, read as ``fill``), the grasp centre
    ``(row, col)`` pixels, the closing axis' image ``angle`` (rad; 0 for
    suction), its camera depth (m), the planner's ``quality``, the approach's
    angle from the optical axis (rad), the opening (m; 0 for suction) and the
    gripper's index among ``n_grippers``. A lab's logged attempt
    (:func:`sfo_repro.attempt_log.learned_inputs`) and a planned candidate
    (:func:`candidate_features`) both come here."""
    window = crop_depth(depth, centre, angle, CROP_SIZE, fill)
    crop = np.clip((window - grasp_depth) / DEPTH_SCALE, -CLIP, CLIP)
    pooled = crop.reshape(POOLED, POOL, POOLED, POOL).mean(axis=(1, 3)).ravel()
    x = np.zeros(pooled.size + len(SCALARS) + n_grippers, np.float64)
    x[:pooled.size] = pooled
    x[pooled.size:pooled.size + len(SCALARS)] = (float(logit(quality)), float(grasp_depth), float(approach_angle),
                                                 float(width))
    x[pooled.size + len(SCALARS) + int(gripper)] = 1.0
    centred = pooled - pooled.mean()
    norm = float(np.linalg.norm(centred))
    u = centred / norm if norm > 1e-9 else np.zeros_like(centred)
    return x, u


def candidate_features(scene, grasps: list[Grasp], grippers: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """``(X, U)`` of planned ``grasps`` on a prepared scene (see the module docstring).

    X : (n, 256 + 4 + len(grippers)) float64 features.  U : (n, 256) float64
    unit look-alike vectors (zero when the crop is flat).
    """
    n, G = len(grasps), len(grippers)
    X = np.zeros((n, POOLED * POOLED + len(SCALARS) + G), np.float64)
    U = np.zeros((n, POOLED * POOLED), np.float64)
    if n == 0:
        return X, U
    fill = background_depth(scene)
    optical = np.asarray(scene.camera_pose, np.float64)[:3, 2]
    for i, g in enumerate(grasps):
        centre, angle, z = grasp_geometry(scene, g)
        jaw = g.axis is not None
        a = np.asarray(g.approach, np.float64)
        cos = float(np.clip(np.dot(a, optical) / np.linalg.norm(a), -1.0, 1.0))
        X[i], U[i] = grasp_features(scene.depth, fill, centre, angle if jaw else 0.0, z, quality=g.quality,
                                    approach_angle=float(np.arccos(cos)),
                                    width=float(g.width) if jaw and g.width is not None else 0.0,
                                    gripper=grippers.index(g.gripper), n_grippers=G)
    return X, U


# --------------------------------------------------------------------- network


@dataclass(frozen=True, eq=False)
class CorrectionModel:
    """The across-heap correction ``f(x)``: standardised features, one hidden
    ReLU layer of ``hidden`` (32) units, one output added to the log-odds.

    arrays : ``mean``, ``std`` (F,), ``w1`` (F, H), ``b1`` (H,), ``w2`` (H,),
        ``b2`` () -- float64 for the forward pass, stored as float32.
    record : what the training wrote (environment, grippers, heaps, samples,
        held-out AUC, seeds; :mod:`sfo_repro.studies.learned`).
    digest : 16 hex of SHA-256 over the arrays' bytes and the record.
    """

    arrays: dict
    record: dict
    digest: str

    def offset(self, X: np.ndarray) -> np.ndarray:
        """(n,) log-odds corrections of feature rows ``X``."""
        a = self.arrays
        z = (np.asarray(X, np.float64) - a["mean"]) / a["std"]
        h = np.maximum(z @ a["w1"] + a["b1"], 0.0)
        return h @ a["w2"] + float(a["b2"])

    @property
    def grippers(self) -> tuple[str, ...]:
        return tuple(self.record.get("grippers", ()))


ARRAY_NAMES = ("mean", "std", "w1", "b1", "w2", "b2")


def model_digest(arrays: dict, record: dict) -> str:
    h = hashlib.sha256()
    for name in ARRAY_NAMES:
        h.update(name.encode())
        h.update(np.ascontiguousarray(arrays[name], np.float32).tobytes())
    h.update(json.dumps({k: v for k, v in record.items() if k != "digest"}, sort_keys=True).encode())
    return h.hexdigest()[:16]


def make_model(arrays: dict, record: dict) -> CorrectionModel:
    arrays = {k: np.asarray(arrays[k], np.float32).astype(np.float64) for k in ARRAY_NAMES}
    return CorrectionModel(arrays, dict(record), model_digest(arrays, record))


def shipped_dir() -> Path:
    """``sfo_repro/weights/learned/``: one ``<env>.npz`` + ``<env>.json`` per shipped object set."""
    return Path(__file__).resolve().parent.parent / "weights" / "learned"


def cache_weights_dir() -> Path:
    """``<cache>/learned/weights/``: weights the learning study trains, named by digest."""
    from sfo_repro.paths import cache_dir

    return cache_dir() / "learned" / "weights"


def save_model(path_stem: Path, model: CorrectionModel) -> tuple[Path, Path]:
    """``<stem>.npz`` (float32 arrays, no pickle) and ``<stem>.json`` (record with digest)."""
    from sfo_repro.paths import atomic_write_text

    path_stem = Path(path_stem)
    path_stem.parent.mkdir(parents=True, exist_ok=True)
    npz = path_stem.with_suffix(".npz")
    tmp = npz.with_suffix(".tmp.npz")
    np.savez(tmp, **{k: np.asarray(model.arrays[k], np.float32) for k in ARRAY_NAMES})
    tmp.replace(npz)
    rec = atomic_write_text(path_stem.with_suffix(".json"),
                            json.dumps({**model.record, "digest": model.digest}, indent=2, sort_keys=True) + "\n")
    return npz, rec


def load_model(path_stem: Path) -> CorrectionModel:
    """The model saved by :func:`save_model` at ``path_stem`` (its digest checked)."""
    path_stem = Path(path_stem)
    npz, rec = path_stem.with_suffix(".npz"), path_stem.with_suffix(".json")
    try:
        record = json.loads(rec.read_text())
        with np.load(npz, allow_pickle=False) as z:
            arrays = {k: z[k] for k in ARRAY_NAMES}
    except (OSError, ValueError, KeyError) as exc:
        raise UserInputError(f"cannot read the learned policy's weights {npz} / {rec}: {exc}") from None
    if record.get("format") != LEARNED_FORMAT:
        raise UserInputError(f"{rec}: weights format {record.get('format')!r}, this code reads {LEARNED_FORMAT}: "
                             "re-train them (sfo-repro train-learned)")
    model = make_model(arrays, {k: v for k, v in record.items() if k != "digest"})
    if record.get("digest") not in (None, model.digest):
        raise UserInputError(f"{npz}: its arrays do not match the digest its record names ({record['digest']}); "
                             "the files were changed or mixed: re-train them (sfo-repro train-learned)")
    return model


def resolve_model(settings: LearnedSettings, env: str) -> CorrectionModel | None:
    """The correction network ``settings`` names for environment ``env``
    (``None`` when ``across`` is off)."""
    if not settings.across:
        return None
    if settings.weights == "shipped":
        stem = shipped_dir() / env
        if not stem.with_suffix(".npz").exists():
            raise UserInputError(f"no shipped weights of the learned policy for {env!r} (shipped: "
                                 f"{', '.join(sorted(p.stem for p in shipped_dir().glob('*.npz'))) or 'none'}); "
                                 f"train them with `sfo-repro train-learned --env {env}`, or run with "
                                 "--set policy.learned.across=false")
        return load_model(stem)
    stem = cache_weights_dir() / settings.weights
    if stem.with_suffix(".npz").exists():
        return load_model(stem)
    for rec in sorted(shipped_dir().glob("*.json")):  # a shipped network named by its digest (another set's)
        try:
            if json.loads(rec.read_text()).get("digest") == settings.weights:
                return load_model(rec.with_suffix(""))
        except (OSError, ValueError):
            continue
    raise UserInputError(f"no learned-policy weights with digest {settings.weights} in {cache_weights_dir()} "
                         f"or among the shipped ones ({shipped_dir()})")


# ---------------------------------------------------------------------- policy


class LearnedPolicy(Policy):
    """Markov's choice on corrected probabilities (module docstring).

    State: the heap's memory per gripper (attempts and rewards). After each
    attempt :attr:`experience` holds one row per attempt of the heap so far
    (features, gripper, log-odds, reward, the corrections), which the
    learning study collects as training data; it is cleared by :meth:`reset`.
    """

    name = "learned"

    def __init__(self, settings: LearnedSettings | None = None, model: CorrectionModel | None = None):
        self.settings = LearnedSettings() if settings is None else settings
        if self.settings.across and model is None:
            raise UserInputError("the learned policy's across-heap memory needs its network "
                                 "(resolve_model), or policy.learned.across=false")
        self.model = model if self.settings.across else None
        self._view: StepView | None = None
        self._pending: dict | None = None
        self.memory: list[tuple[int, np.ndarray, float]] = []
        self.experience: list[dict] = []

    def reset(self) -> None:
        self._view = None
        self._pending = None
        self.memory = []
        self.experience = []

    def masks(self, view: StepView) -> dict[str, np.ndarray]:
        self._view = view  # the view the candidates are planned on (choose reads it)
        return {}

    def corrected(self, view: StepView, flat: list[Grasp]) -> dict[str, np.ndarray]:
        """Features and corrections of the candidates ``flat`` (arrays by name:
        ``X``, ``U``, ``gripper`` index, ``logit_q``, ``offset``, ``p_across``, ``p``)."""
        grippers = view.grippers
        X, U = candidate_features(view.scene, flat, grippers)
        lq = X[:, POOLED * POOLED]
        off = self.model.offset(X) if self.model is not None else np.zeros(len(flat))
        p_across = sigmoid(lq + off)
        gi = np.array([grippers.index(c.gripper) for c in flat], np.int64)
        p = p_across
        if self.settings.within and self.memory:
            a = self.settings.prior
            num = a * p_across
            den = np.full(len(flat), a)
            for k, u, r in self.memory:
                w = np.exp((U @ u - 1.0) / self.settings.bandwidth) * (gi == k)
                num = num + w * r
                den = den + w
            p = num / den
        return {"X": X, "U": U, "gripper": gi, "logit_q": lq, "offset": off, "p_across": p_across, "p": p}

    def choose(self, candidates: dict[str, list[Grasp]], grippers: tuple[str, ...],
               rng: np.random.Generator) -> Grasp | None:
        flat = [c for g in grippers for c in candidates.get(g, ())]
        if not flat or (not self.settings.within and not self.settings.across) or self._view is None:
            self._pending = None
            chosen = best_grasp(candidates, grippers, rng)
            if chosen is not None and self._view is not None:
                c = self.corrected(self._view, [chosen])
                self._pending = {k: v[0] for k, v in c.items()}
            return chosen
        c = self.corrected(self._view, flat)
        adjusted: dict[str, list[Grasp]] = {g: [] for g in grippers}
        where = {}
        for i, g in enumerate(flat):
            a = replace(g, quality=float(c["p"][i]))
            adjusted[g.gripper].append(a)
            where[id(a)] = i
        pick = best_grasp(adjusted, grippers, rng)
        if pick is None:
            self._pending = None
            return None
        i = where[id(pick)]
        self._pending = {k: v[i] for k, v in c.items()}
        return flat[i]

    def update(self, feedback: Feedback) -> None:
        pend, self._pending = self._pending, None
        if pend is None:
            return
        r = float(bool(feedback.success))
        self.memory.append((int(pend["gripper"]), pend["U"], r))
        self.experience.append({**pend, "reward": r})

    def state(self) -> dict:
        counts: dict[int, list[int]] = {}
        for k, _, r in self.memory:
            counts.setdefault(k, [0, 0])[int(r)] += 1
        return {"memory": {str(k): {"failures": v[0], "successes": v[1]} for k, v in sorted(counts.items())}}

    def params(self) -> dict:
        out = {k: v for k, v in asdict(self.settings).items()}
        if self.model is not None:
            out["weights_digest"] = self.model.digest
        return out


def experience_arrays(rows: list[dict]) -> dict[str, np.ndarray]:
    """The policy's :attr:`LearnedPolicy.experience` rows as stacked arrays."""
    names = ("X", "U", "gripper", "logit_q", "offset", "p_across", "p", "reward")
    if not rows:
        return {}
    return {k: np.stack([np.asarray(r[k]) for r in rows]) for k in names}
