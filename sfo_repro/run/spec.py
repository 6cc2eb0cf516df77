"""The run description: everything that decides a run's numbers, by value,
and its digest (the key of every run folder and cache).

As Gymnasium's versioned ``EnvSpec``: a setting outside :class:`RunConfig`
would be a silent stale-result bug, so every setting that can change a trial
is a field here (nested settings by value), and :meth:`RunConfig.digest`
hashes their canonical JSON with the object set's content hash.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

from sfo_repro import SIM_VERSION
from sfo_repro.environments import EnvSpec, get_env
from sfo_repro.episode import MAX_FAILURES
from sfo_repro.errors import UserInputError
from sfo_repro.perception import PERCEPTIONS
from sfo_repro.perception.estimated import TrackingSettings
from sfo_repro.perception.segmentation import SegmentationSettings
from sfo_repro.planner import PlannerSettings
from sfo_repro.policies import DEFAULT_RADIUS, PolicySettings
from sfo_repro.sim.settings import SimSettings
from sfo_repro.timing import TimingModel


@dataclass(frozen=True)
class RunConfig:
    """The run description: everything that decides a run's numbers, by value
    (except which policies and how many trials: those only select *which*
    trials exist).

    env : environment name (its :class:`~sfo_repro.environments.EnvSpec`'s
        contents enter :meth:`describe`).  seed : root seed (>= 0).
    radius, min_radius : circle/swap disc radius r and swap's floor r' (metres).
    perception : ``"oracle"`` (the paper's simulation) or ``"estimated"`` (depth only).
    max_failures : rule (c).
    persist_cache : the cache policy's failure cache carries over from trial
        ``i`` to ``i + 1`` (the paper notes it can). Its trials then run in
        trial order in the calling process (:func:`run_persistent`), whatever
        ``workers``, so the log is the same for any worker count; finishing
        such a run re-runs all its cache trials from trial 0.
    timing : the attempt-time model.
    sim : the world's constants (:class:`~sfo_repro.sim.settings.SimSettings`).
    planner : the planner's settings (:class:`~sfo_repro.planner.PlannerSettings`).
    policy : the policies' other constants (:class:`~sfo_repro.policies.PolicySettings`).
    segmentation, tracking : the estimated perception's settings
        (:class:`~sfo_repro.perception.segmentation.SegmentationSettings`,
        :class:`~sfo_repro.perception.estimated.TrackingSettings`; in the
        digest under either perception, so a change never reuses a trial).
    variant : the name of the modelling variant this configuration is
        (:mod:`sfo_repro.variants`; ``None`` = the default model). The
        variant's overrides are already applied to ``sim``/``planner``/
        ``timing``; the name is recorded and keys the cache too, so two
        variants never share a cached trial.

    :meth:`describe` is the canonical, JSON-safe description (object set and
    weights digests included) and :meth:`digest` its hash: run folders,
    ``run.json`` and the cached runs of :mod:`sfo_repro.experiments` are
    keyed on it, so changing any setting can never reuse stale trials.
    ``SIM_VERSION`` stays for changes of code.
    """

    env: str
    seed: int = 0
    radius: float = DEFAULT_RADIUS
    min_radius: float | None = None
    perception: str = "oracle"
    max_failures: int = MAX_FAILURES
    persist_cache: bool = False
    timing: TimingModel = field(default_factory=TimingModel)
    sim: SimSettings = field(default_factory=SimSettings)
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    policy: PolicySettings = field(default_factory=PolicySettings)
    segmentation: SegmentationSettings = field(default_factory=SegmentationSettings)
    tracking: TrackingSettings = field(default_factory=TrackingSettings)
    variant: str | None = None
    sim_version: str = SIM_VERSION

    def __post_init__(self):
        get_env(self.env)
        if self.seed < 0:
            raise UserInputError(f"seed must be >= 0, got {self.seed}")
        if not self.radius > 0:
            raise UserInputError(f"radius must be > 0 metres, got {self.radius}")
        if self.min_radius is not None and not 0 < self.min_radius <= self.radius:
            raise UserInputError(f"min radius must lie in (0, radius], got {self.min_radius}")
        if self.perception not in PERCEPTIONS:
            raise UserInputError(f"unknown perception {self.perception!r} (choose from {', '.join(PERCEPTIONS)})")
        if self.max_failures < 1:
            raise UserInputError("max_failures must be >= 1")

    @property
    def spec(self) -> EnvSpec:
        return get_env(self.env)

    def to_dict(self) -> dict:
        """The configuration's own fields, nested settings as dicts (JSON-safe;
        the world's as :meth:`SimSettings.to_dict` gives them)."""
        d = asdict(self)
        d["sim"] = self.sim.to_dict()
        d["planner"] = self.planner.to_dict()
        if self.policy.learned is None:  # a run without the learned policy: its description as before
            d["policy"].pop("learned", None)
        return _plain(d)

    def for_policies(self, policies) -> "RunConfig":
        """This description fit to run ``policies``: with ``learned`` among
        them and no learned settings yet, the defaults
        (:class:`~sfo_repro.policies.learned.LearnedSettings`); otherwise unchanged."""
        from dataclasses import replace

        from sfo_repro.policies import LearnedSettings

        if "learned" in policies and self.policy.learned is None:
            return replace(self, policy=replace(self.policy, learned=LearnedSettings()))
        return self

    def describe(self, object_set_hash: str | None = None) -> dict:
        """Everything that decides a trial, by value: :meth:`to_dict`, the
        environment's contents (grippers, coding, object set, timing), the
        object set's content hash (``object_set_hash``; looked up when
        ``None``), the embedding weights' digest under estimated perception,
        and the planner's shipped data digest when it has one."""
        from sfo_repro.planner import planner_data_digest

        env = self.spec
        d = {"config": self.to_dict(), "env_spec": _plain(asdict(env)),
             "object_set": {"name": env.object_set,
                            "hash": object_set_hash if object_set_hash is not None else _object_set_hash(env.object_set)}}
        if self.perception == "estimated":  # the segments' embeddings, hence the numbers, depend on the weights
            from sfo_repro.perception.embedding import weights_digest

            d["embedding_digest"] = weights_digest()
        if self.policy.learned is not None and self.policy.learned.across:
            from sfo_repro.policies import resolve_model

            d["learned_weights_digest"] = resolve_model(self.policy.learned, self.env).digest
        data = planner_data_digest(self.planner)
        if data is not None:
            d["planner_data_digest"] = data
        return d

    def digest(self, object_set_hash: str | None = None) -> str:
        """16 hex characters of SHA-256 over the canonical JSON of :meth:`describe`."""
        return canonical_digest(self.describe(object_set_hash))


def canonical_digest(obj) -> str:
    """16 hex characters of SHA-256 over ``obj``'s canonical JSON (sorted
    keys, no whitespace, floats as ``repr``: equal descriptions, equal digests)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _plain(obj):
    """``asdict`` output made JSON-safe: tuples as lists, recursively."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    return obj


def _object_set_hash(name: str) -> str | None:
    from sfo_repro.objects.sets import load_object_set

    return load_object_set(name).hash
