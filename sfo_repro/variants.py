"""Modelling variants: the run description with some settings changed.

The paper leaves many constants open (environment.md lists them with our
choices). A *variant* changes some of them and nothing else:

- ``--set sim.outcome.exec_position_std=0.004`` (repeatable) overrides one field of
  the run description: ``sim.<field>`` (:class:`~sfo_repro.sim.settings.SimSettings`),
  ``planner.<field>`` or ``planner.<sub>.<field>``
  (:class:`~sfo_repro.planner.PlannerSettings` and its ``suction``, ``jaw``,
  ``cem`` parts), ``timing.<field>`` (:class:`~sfo_repro.timing.TimingModel`);
  the value is a JSON literal (``0.004``, ``true``, ``[0.4, 1.0]``) or a bare
  string;
- ``--variant NAME`` applies a named set of overrides from :data:`VARIANTS`.

:func:`apply_variant` returns the :class:`~sfo_repro.run.spec.RunConfig` with
the overrides applied (each settings class validates itself) and ``variant``
set to the name (``NAME``, or a canonical ``set:...`` label for ad-hoc
``--set`` overrides). The name is part of the run's digest, so two variants
never share a cached trial, and it is recorded in ``run.json`` and in every
artefact's provenance.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from typing import Any

from sfo_repro.environments import ENVIRONMENTS
from sfo_repro.errors import UserInputError

#: Every registered environment (the registry's order), for the variants that give
#: the simulated environments the robot world's effects (``sim.robot.robot_envs``: by
#: default only ``physical``): a new environment is covered the day it is registered.
_ALL_ENVS = list(ENVIRONMENTS)

#: Named variants: name -> {dotted field: value}; the default model is no
#: variant at all. These are the sensitivity study's, one open choice each,
#: fixed (with the range's source, environment.md "Sensitivity") before any
#: was run.
VARIANTS: dict[str, dict[str, Any]] = {
    # execution noise: none (a perfect arm) and twice the default 2 mm / 2 deg
    "exec_noise_0": {"sim.outcome.exec_position_std": 0.0, "sim.outcome.exec_angle_std": 0.0},
    "exec_noise_4": {"sim.outcome.exec_position_std": 0.004, "sim.outcome.exec_angle_std": 0.06981317007977318},  # 4 deg
    # object friction shifted by 0.1, down and up (first read as Dex-Net's robust-metric friction
    # sigma; dex-net's config value 0.1 is a variance) ...
    "friction_minus_0.1": {"sim.outcome.object_friction_shift": -0.1},
    "friction_plus_0.1": {"sim.outcome.object_friction_shift": 0.1},
    # ... and by that config's sigma, sqrt(0.1) ~ 0.32 (ParamsGaussianRV takes 0.1 as the covariance)
    "friction_minus_0.32": {"sim.outcome.object_friction_shift": -0.31622776601683794},
    "friction_plus_0.32": {"sim.outcome.object_friction_shift": 0.31622776601683794},
    # the outcome and the camera on the objects' own meshes instead of the convex parts
    "geometry_mesh": {"sim.outcome.geometry": "mesh"},
    # the world's suction seal tolerance: half and 1.5 x Dex-Net 3.0's "about 10 %"
    "seal_5pct": {"sim.outcome.seal_tolerance": 0.05},
    "seal_15pct": {"sim.outcome.seal_tolerance": 0.15},
    # the robot world's effects in every environment, one at a time
    "depth_noise_on": {"sim.robot.robot_envs": _ALL_ENVS, "sim.robot.depth_noise_model": "gqcnn_gp",
                       "sim.robot.contact_disturbance": False},
    "contact_on": {"sim.robot.robot_envs": _ALL_ENVS, "sim.robot.contact_disturbance": True, "sim.robot.depth_noise_model": "none"},
    # the planner's sampling budget: half and double the cross-entropy samples
    "budget_half": {"planner.cem.n_seed_samples": 125, "planner.cem.n_gmm_samples": 50},
    "budget_double": {"planner.cem.n_seed_samples": 500, "planner.cem.n_gmm_samples": 200},
    # the planner's quality: the analytic scores compared as they are, no calibrated scale
    "ranking_analytic": {"planner.ranking": "analytic"},
    # the physical emulation's effects switched one at a time in the robot world only
    # (environment.md, "Physical emulation"; its defaults: no depth noise, contact on)
    "physical_depth_noise_gp": {"sim.robot.depth_noise_model": "gqcnn_gp"},
    "physical_depth_noise_gqcnn": {"sim.robot.depth_noise_model": "gqcnn"},
    "physical_no_contact": {"sim.robot.contact_disturbance": False},
}

#: Settings a variant may change, by the first component of its path.
ROOTS = ("sim", "planner", "timing", "policy", "segmentation", "tracking")


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"sim.outcome.exec_position_std=0.004"`` -> ``("sim.outcome.exec_position_std", 0.004)``."""
    if "=" not in text:
        raise UserInputError(f"--set {text!r}: expected PATH=VALUE, e.g. sim.outcome.exec_position_std=0.004")
    path, raw = (x.strip() for x in text.split("=", 1))
    if not path or path.split(".")[0] not in ROOTS or len(path.split(".")) < 2:
        raise UserInputError(f"--set {text!r}: the path must start with one of {', '.join(r + '.' for r in ROOTS)} "
                             "and name a field")
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw
    return path, value


def overrides_of(assignments: Sequence[str] | None = None, variant: str | None = None) -> dict[str, Any]:
    """The overrides of a named variant followed by ``--set`` assignments
    (later ones win)."""
    out: dict[str, Any] = {}
    if variant is not None:
        if variant not in VARIANTS:
            known = ", ".join(sorted(VARIANTS)) or "none registered"
            raise UserInputError(f"unknown variant {variant!r} (known: {known})")
        out.update(VARIANTS[variant])
    for text in assignments or ():
        path, value = parse_assignment(text)
        out[path] = value
    return out


def variant_label(assignments: Sequence[str] | None = None, variant: str | None = None) -> str | None:
    """The name recorded for a variant: ``NAME``, ``NAME+set:a=1,b=2``, ``set:a=1`` or ``None``."""
    sets = overrides_of(assignments) if assignments else {}
    parts = ([variant] if variant else []) + (
        ["set:" + ",".join(f"{k}={json.dumps(v, sort_keys=True)}" for k, v in sorted(sets.items()))] if sets else [])
    return "+".join(parts) or None


def apply_overrides(config, overrides: Mapping[str, Any]):
    """``config`` with each dotted field replaced; the settings classes check
    the new values. Unknown fields and values of the wrong type raise
    :class:`UserInputError` naming the path."""
    for path, value in overrides.items():
        root, *rest = path.split(".")
        if root not in ROOTS or not rest:
            raise UserInputError(f"cannot set {path!r}: the path must start with one of {', '.join(ROOTS)}")
        try:
            new = _replace(getattr(config, root), rest, value, path)
        except (TypeError, ValueError) as exc:
            raise UserInputError(f"cannot set {path}={value!r}: {exc}") from None
        config = dataclasses.replace(config, **{root: new})
    return config


def apply_variant(config, assignments: Sequence[str] | None = None, variant: str | None = None):
    """``config`` under a named variant and/or ``--set`` assignments, with
    ``variant`` set to :func:`variant_label` (unchanged when there are none)."""
    overrides = overrides_of(assignments, variant)
    if not overrides and variant is None:
        return config
    return dataclasses.replace(apply_overrides(config, overrides), variant=variant_label(assignments, variant))


def _replace(obj, fields: list[str], value, path: str):
    name = fields[0]
    known = {f.name: f for f in dataclasses.fields(obj)}
    if name not in known:
        raise UserInputError(f"cannot set {path!r}: {type(obj).__name__} has no field {name!r} "
                             f"(fields: {', '.join(sorted(known))})")
    current = getattr(obj, name)
    if "settings" in known[name].metadata:  # an optional group (policy.learned)
        if len(fields) == 1:
            raise UserInputError(f"cannot set {path!r}: it is a group of settings; set one of its fields "
                                 f"({', '.join(f.name for f in dataclasses.fields(known[name].metadata['settings']))})")
        if current is None:
            current = known[name].metadata["settings"]()  # its defaults
    if len(fields) > 1:
        if not dataclasses.is_dataclass(current):
            raise UserInputError(f"cannot set {path!r}: {name!r} is not a group of settings")
        return dataclasses.replace(obj, **{name: _replace(current, fields[1:], value, path)})
    return dataclasses.replace(obj, **{name: _coerce(current, value, path)})


def _coerce(current, value, path: str):
    """``value`` as the type of the field's current value."""
    if dataclasses.is_dataclass(current):
        raise UserInputError(f"cannot set {path!r}: it is a group of settings; set one of its fields")
    if isinstance(current, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(current, int) and not isinstance(current, bool):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif isinstance(current, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif isinstance(current, tuple):
        if isinstance(value, (list, tuple)) and len(value) == len(current):
            return tuple(_coerce(c, v, path) for c, v in zip(current, value))
        if isinstance(value, (list, tuple)) and all(isinstance(c, str) for c in current) \
                and all(isinstance(v, str) for v in value):
            return tuple(value)  # a list of names (e.g. environments) of any length
    elif current is None or isinstance(current, str):
        return value
    raise UserInputError(f"cannot set {path}={value!r}: expected a value like {current!r}")
