"""A grasp-quality network (GQ-CNN stand-in), numpy only: the crops, the
forward pass and the shipped weights. **Not the default ranking**: it is used
only with ``PlannerSettings.ranking = "gqcnn"`` (environment.md, "Grasp-quality
network (not the default)").

Dex-Net 4.0 ranks grasps with one GQ-CNN per gripper kind, trained on grasps
labelled by a robust analytic model; this module is our stand-in for the
network. Its labels and its training live in :mod:`sfo_repro.studies.gqcnn_labels`
and :mod:`sfo_repro.studies.train_gqcnn` (they need the simulator and torch);
the planner never imports torch.

Crops (:func:`crop_depth`, :func:`grasp_inputs`)
-----------------------------------------------
A grasp's image is a ``crop_size`` x ``crop_size`` (32) window of the *depth*
image centred on the grasp centre projected into the image, sampled
bilinearly at pixel spacing. For a parallel jaw the window is rotated so that
the closing axis (projected into the image) runs along the crop's columns,
as gqcnn aligns its crops with the grasp axis; a suction crop is not rotated
(the cup is round). Values are ``(depth - grasp depth) / depth_scale``, the
grasp depth being the camera-frame depth of the grasp centre (gqcnn's
``im_depth_sub`` input mode), clipped to +-``clip``; missing depth and
positions outside the image read as the image's largest depth (background).

Why 32 px: gqcnn's Dex-Net 4.0 policies cut 96 x 96 crops from a PhoXi image
at ~1.5 mm per pixel, a ~0.14 m window; our 160 x 120 camera has 3.1-3.9 mm
per pixel on the heap, so 32 px is a 0.10-0.125 m window, about the same
field of view (a whole sfo object and its neighbours' edges) at our
resolution. ``depth_scale`` 5 cm is half a typical object's extent.

Besides the image, the network gets a few scalars (gqcnn's "pose" stream):
the grasp depth in metres (both kinds); for suction the approach's angle from
the optical axis (radians); for a jaw the planned opening ``Grasp.width``
and the gripper's ``max_opening`` (metres), so that EGAD's two jaws share one
network. Scalars are standardised by the training set's mean and spread,
which ship with the weights.

Network (:func:`forward`)
-------------------------
Per gripper kind, on the (1, 32, 32) crop: conv 5x5 (16) - ReLU - max-pool 2,
conv 3x3 (32) - ReLU - max-pool 2, conv 3x3 (32) - ReLU - max-pool 2 (4 x 4),
a 64-unit layer on the flattened 512 features; the scalars through a 16-unit
layer; both concatenated, a 64-unit layer, one logit; success probability =
sigmoid(logit). "Same" padding everywhere. ~53 k parameters per kind (~0.2 MB
as float32), against gqcnn's ~18 M for Dex-Net 2.0's network: we have
~10^4-10^5 labelled grasps, not 6.7 M, and a 32 px image.

The forward pass here is numpy in float64 on float32 weights; it equals the
torch model's float32 output to ~1e-6 (``tests/test_gqcnn.py``) and is
deterministic for one image on one machine.

Weights (:func:`load_gqcnn`)
----------------------------
``sfo_repro/weights/gqcnn.npz`` (arrays ``<kind>.<name>``, float32, no
pickle) and ``gqcnn.json`` (format, settings, dataset size, seeds, held-out
AUC, calibration table). :func:`gqcnn_digest` hashes both; it enters a run's
description when the ranking is ``"gqcnn"``
(:func:`sfo_repro.planner.planner_data_digest`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from sfo_repro.crops import CLIP, CROP_SIZE, DEPTH_SCALE, background_depth, crop_depth, grasp_geometry  # noqa: F401 - re-exported: the crops live in sfo_repro.crops

#: Format of the weights; bump when the crop, the inputs or the network change.
GQCNN_FORMAT = 1
WEIGHTS_FILE = "gqcnn.npz"
RECORD_FILE = "gqcnn.json"
KINDS = ("suction", "jaw")


def weights_dir() -> Path:
    """``sfo_repro/weights/`` (package data; the embedding's weights live there too)."""
    return Path(__file__).resolve().parent.parent / "weights"


@dataclass(frozen=True)
class GqcnnSettings:
    """The crop, the inputs and the network's shape (recorded with the weights).

    crop_size : pixels (32; see the module docstring).
    depth_scale : metres; relative depths are divided by it.
    clip : relative depths (after scaling) are clipped to +- this (3: 15 cm,
        deeper than the bin's walls are high).
    channels : the three conv stages' widths.
    kernels : their kernel sizes.
    hidden : width of the image features' layer and of the joint layer.
    scalar_hidden : width of the scalars' layer.
    pool : candidates per gripper the analytic search hands to the network
        under ``ranking = "gqcnn"`` (30, three times ``max_candidates``); the
        network re-ranks them and the best ``max_candidates`` are returned.
        The label study labels the same pool, so the network is trained on
        the grasps it will rank.
    """

    crop_size: int = CROP_SIZE
    depth_scale: float = DEPTH_SCALE
    clip: float = CLIP
    channels: tuple[int, int, int] = (16, 32, 32)
    kernels: tuple[int, int, int] = (5, 3, 3)
    hidden: int = 64
    scalar_hidden: int = 16
    pool: int = 30


#: Scalars per kind (see the module docstring), in order.
SCALARS = {"suction": ("grasp_depth", "approach_angle"), "jaw": ("grasp_depth", "width", "max_opening")}


# --------------------------------------------------------------------- crops


def grasp_inputs(scene, grasps, gripper, settings: GqcnnSettings = GqcnnSettings()) -> tuple[np.ndarray, np.ndarray]:
    """The network's inputs for ``grasps`` of one ``gripper`` on a prepared scene.

    Returns (crops (n, 1, S, S) float32, scalars (n, k) float64, raw; see
    :data:`SCALARS`).
    """
    S = settings.crop_size
    fill = background_depth(scene)
    kind = gripper.kind
    crops = np.zeros((len(grasps), 1, S, S), np.float32)
    scalars = np.zeros((len(grasps), len(SCALARS[kind])), np.float64)
    for i, g in enumerate(grasps):
        centre, angle, z = grasp_geometry(scene, g)
        window = crop_depth(scene.depth, centre, angle if kind == "jaw" else 0.0, S, fill)
        crops[i, 0] = np.clip((window - z) / settings.depth_scale, -settings.clip, settings.clip)
        if kind == "suction":
            a = np.asarray(g.approach, np.float64)
            optical = np.asarray(scene.camera_pose, np.float64)[:3, 2]
            cos = float(np.clip(np.dot(a, optical) / np.linalg.norm(a), -1.0, 1.0))
            scalars[i] = (z, float(np.arccos(cos)))
        else:
            scalars[i] = (z, float(g.width if g.width is not None else gripper.max_opening), gripper.max_opening)
    return crops, scalars


# ------------------------------------------------------------------- network


def _conv_same(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n, C, H, W) * (O, C, k, k) 'same' cross-correlation + bias, as torch's Conv2d."""
    k = w.shape[-1]
    p = k // 2
    xp = np.pad(x, ((0, 0), (0, 0), (p, p), (p, p)))
    win = np.lib.stride_tricks.sliding_window_view(xp, (k, k), axis=(2, 3))  # (n, C, H, W, k, k)
    n, C, H, W = x.shape
    cols = win.transpose(0, 2, 3, 1, 4, 5).reshape(n * H * W, C * k * k)
    out = cols @ w.reshape(w.shape[0], -1).T + b
    return out.reshape(n, H, W, -1).transpose(0, 3, 1, 2)


def _pool2(x: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(x[:, :, 0::2, 0::2], x[:, :, 0::2, 1::2]),
                      np.maximum(x[:, :, 1::2, 0::2], x[:, :, 1::2, 1::2]))


def forward(params: dict[str, np.ndarray], crops: np.ndarray, scalars: np.ndarray) -> np.ndarray:
    """Logits (n,) of the network ``params`` (the torch state's names, see
    :func:`sfo_repro.studies.train_gqcnn.build_network`) on (n, 1, S, S)
    crops and (n, k) *standardised* scalars; float64."""
    x = np.asarray(crops, np.float64)
    for i in range(3):
        x = _pool2(np.maximum(_conv_same(x, params[f"conv{i}.weight"].astype(np.float64),
                                         params[f"conv{i}.bias"].astype(np.float64)), 0.0))
    f = x.reshape(len(x), -1)

    def lin(name, v):
        return v @ params[f"{name}.weight"].astype(np.float64).T + params[f"{name}.bias"].astype(np.float64)

    h_img = np.maximum(lin("image", f), 0.0)
    h_sc = np.maximum(lin("scalar", np.asarray(scalars, np.float64)), 0.0)
    h = np.maximum(lin("joint", np.concatenate([h_img, h_sc], axis=1)), 0.0)
    return lin("out", h)[:, 0]


@dataclass(frozen=True, eq=False)
class GqcnnModel:
    """The shipped networks: per kind, parameters and the scalars' standardisation."""

    params: dict
    scalar_mean: dict
    scalar_std: dict
    settings: GqcnnSettings
    record: dict

    def probability(self, kind: str, crops: np.ndarray, scalars: np.ndarray) -> np.ndarray:
        """(n,) success probabilities for raw inputs of :func:`grasp_inputs`."""
        if len(crops) == 0:
            return np.zeros(0)
        z = (np.asarray(scalars, np.float64) - self.scalar_mean[kind]) / self.scalar_std[kind]
        logit = forward(self.params[kind], crops, z)
        return 1.0 / (1.0 + np.exp(-logit))

    def score(self, scene, grasps, gripper) -> np.ndarray:
        """(n,) success probabilities of ``grasps`` of ``gripper`` on ``scene``:
        one batched forward pass."""
        crops, scalars = grasp_inputs(scene, grasps, gripper, self.settings)
        return self.probability(gripper.kind, crops, scalars)


def settings_from(record: dict) -> GqcnnSettings:
    s = dict(record["settings"])
    for k in ("channels", "kernels"):
        s[k] = tuple(s[k])
    return GqcnnSettings(**s)


def model_from_arrays(arrays: dict[str, np.ndarray], record: dict) -> GqcnnModel:
    """The model of saved ``arrays`` (``<kind>.<name>``) and their record."""
    params: dict = {}
    mean: dict = {}
    std: dict = {}
    for key, v in arrays.items():
        kind, name = key.split(".", 1)
        if name == "scalar_mean":
            mean[kind] = np.asarray(v, np.float64)
        elif name == "scalar_std":
            std[kind] = np.asarray(v, np.float64)
        else:
            params.setdefault(kind, {})[name] = np.asarray(v, np.float32)
    return GqcnnModel(params=params, scalar_mean=mean, scalar_std=std, settings=settings_from(record), record=record)


@lru_cache(maxsize=4)
def _load(directory: str) -> GqcnnModel:
    d = Path(directory)
    record = json.loads((d / RECORD_FILE).read_text())
    if record.get("format") != GQCNN_FORMAT:
        raise ValueError(f"{d / RECORD_FILE}: format {record.get('format')}, expected {GQCNN_FORMAT}")
    with np.load(d / WEIGHTS_FILE, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return model_from_arrays(arrays, record)


def load_gqcnn(directory: str | Path | None = None) -> GqcnnModel:
    """The shipped networks (or ``directory``'s), read once per process."""
    return _load(str(weights_dir() if directory is None else Path(directory)))


def gqcnn_digest(directory: str | Path | None = None) -> str:
    """SHA-256 (hex, 16 characters) of the weights and their record."""
    d = weights_dir() if directory is None else Path(directory)
    h = hashlib.sha256()
    for name in (WEIGHTS_FILE, RECORD_FILE):
        h.update((d / name).read_bytes())
    return h.hexdigest()[:16]


def save_gqcnn(out_dir: Path, arrays: dict[str, np.ndarray], record: dict) -> tuple[Path, Path]:
    """Write ``gqcnn.npz`` (float32, compressed, no pickle) and ``gqcnn.json``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    wpath, rpath = out_dir / WEIGHTS_FILE, out_dir / RECORD_FILE
    np.savez_compressed(wpath, **{k: np.asarray(v, np.float32) for k, v in sorted(arrays.items())})
    rpath.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    return wpath, rpath


def settings_dict(settings: GqcnnSettings) -> dict:
    return asdict(settings)
