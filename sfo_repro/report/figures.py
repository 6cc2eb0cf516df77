"""Every figure, each returned as a matplotlib ``Figure`` (Agg backend; the
caller saves it with :meth:`sfo_repro.provenance.Artefacts.save_figure`).

- :func:`fig5_physical` -- SFR and MPPH bars with standard errors, MSL with
  quartiles, the paper's bar labels beside ours as black diamonds;
- :func:`fig1_failure_modes` -- one rendered example of each failure label:
  depth crops of simulated heaps with the planned grasp drawn;
- :func:`fig2_policy_masks` -- what cluster, circle and swap mask after one
  failure (and swap after its second), over the depth image;
- :func:`fig3_egad_levels` -- egad objects at complexity levels 5, 15, 25, camera view and mesh;
- :func:`fig4_physical_objects` -- the 12 objects of the ``physical`` environment.

Figures 1-4 show *our* simulation, not the paper's photographs. How Fig. 1's
examples are found (a choice the paper has no counterpart for): heaps of the
given environments are generated from the seed; on each, the planner's
candidates for every gripper are evaluated with the ground-truth outcome model
*as planned* (no execution noise, the heap untouched); the first candidate
showing a label is its example. A label never seen within the heap budget is
shown as an empty panel saying so.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from sfo_repro.policies import DEFAULT_RADIUS  # noqa: E402
from sfo_repro.rng import trial_rng  # noqa: E402


@dataclass(frozen=True)
class FigureSettings:
    """Sizes and search budgets.

    crop_px : side of Fig. 1's depth crops, pixels.
    fig1_envs : environments searched for Fig. 1's examples, in order
        (``physical``: suction + jaw, porous and placement-coded objects;
        ``both``: the type/placement coding; ``plain``: uncoded objects, for
        the physics-only labels).
    fig1_heaps : heaps per environment searched at most.
    fig3_levels : EGAD complexity levels of Fig. 3 (the paper's 5, 15, 25).
    fig3_per_level : objects shown per level.
    max_faces : meshes are decimated (every k-th face) above this, for speed.
    dpi_scale : inches per panel.
    """

    crop_px: int = 72
    fig1_envs: tuple[str, ...] = ("physical", "both", "plain")
    fig1_heaps: int = 3
    fig3_levels: tuple[int, ...] = (5, 15, 25)
    fig3_per_level: int = 3
    max_faces: int = 6000
    panel_in: float = 2.4


SETTINGS = FigureSettings()

#: Fig. 1's labels in display order: Table I's six, then the coded ones.
FIG1_LABELS = ("edge_contact", "uneven_surface", "porous_surface", "broken_seal", "grasp_interference",
               "insufficient_friction", "gripper_type", "gripper_placement", "width_exceeded")
_PAPER_COLOUR = "black"


# ---------------------------------------------------------------------------
# Fig. 5


def fig5_physical(table: pd.DataFrame, *, title: str = "") -> plt.Figure:
    """Fig. 5 from :func:`sfo_repro.report.tables.fig5_table`: (A) SFR and
    (C) MPPH, bars with standard-error bars; (B) MSL, bars with the lower and
    upper quartiles as error bars; the paper's bar labels as black diamonds."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
    x = np.arange(len(table))
    colours = plt.cm.tab10(np.arange(len(table)) % 10)
    panels = (("sfr", "A  sequential failure rate (SFR)", "sfr_se"),
              ("msl", "B  median sequence length (MSL)", None),
              ("mpph", "C  mean picks per hour (MPPH)", "mpph_se"))
    for ax, (metric, label, se) in zip(axes, panels):
        y = table[metric].to_numpy(np.float64)
        if se is not None:
            err = np.nan_to_num(table[se].to_numpy(np.float64))
            yerr = err
        else:
            lo = np.nan_to_num(y - table["msl_q1"].to_numpy(np.float64))
            hi = np.nan_to_num(table["msl_q3"].to_numpy(np.float64) - y)
            yerr = np.vstack([np.maximum(lo, 0), np.maximum(hi, 0)])
        ax.bar(x, np.nan_to_num(y), yerr=yerr, color=colours, capsize=4, edgecolor="black", linewidth=0.5,
               label="ours")
        ax.scatter(x, table[f"{metric}_paper"], marker="D", color=_PAPER_COLOUR, zorder=5, s=28,
                   label="paper (Fig. 5 label)")
        ax.set_xticks(x, [str(p) for p in table["policy"]], rotation=20)
        ax.set_title(label, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    n = ", ".join(f"{p} {int(k)}" for p, k in zip(table["policy"], table["n_trials"]))
    fig.suptitle((title + "\n" if title else "") + f"trials per policy: {n}; error bars: SE (A, C), quartiles (B)",
                 fontsize=9)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------
# helpers for rendered scenes


class _Scene:
    """A generated heap loaded in its own simulator (closed by ``close``)."""

    def __init__(self, env: str, seed: int, trial: int):
        from sfo_repro.objects.sets import load_object_set
        from sfo_repro.perception import make_perception
        from sfo_repro.run import RunConfig, make_episode, make_heap
        from sfo_repro.sim import Simulator

        self.config = RunConfig(env=env, seed=seed)
        self.env = self.config.spec
        self.objects = load_object_set(self.env.object_set, progress=False)
        self.sim = Simulator(self.config.sim)
        self.heap = make_heap(self.sim, self.config, trial, self.objects)
        # the figures' own execution stream, so they never share numbers with a run's trials
        self.episode = make_episode(self.sim, self.config, self.objects.objects, make_perception("oracle"),
                                    exec_stream="figures/exec")
        self.episode.reset(self.heap, seed, trial)
        self.trial = trial

    def view(self):
        return self.sim.observe(), self.episode.view

    def close(self):
        self.sim.close()


def _pixel_of(obs, point) -> tuple[float, float]:
    """(row, col) of a world point in the observation's image."""
    T = np.linalg.inv(obs.camera_pose)
    cam = T[:3, :3] @ np.asarray(point, float) + T[:3, 3]
    rc = obs.intrinsics.project(cam[None])[0]
    return float(rc[0]), float(rc[1])


def _draw_grasp(ax, obs, grasp, offset=(0, 0), colour="red"):
    r0, c0 = offset
    row, col = grasp.pixel
    if grasp.axis is None:
        ax.scatter([col - c0], [row - r0], s=140, facecolors="none", edgecolors=colour, linewidths=2)
        ax.scatter([col - c0], [row - r0], s=8, color=colour)
    else:
        half = 0.5 * (grasp.width or 0.04)
        p = np.asarray(grasp.position, float)
        a = np.asarray(grasp.axis, float)
        (ra, ca), (rb, cb) = _pixel_of(obs, p - half * a), _pixel_of(obs, p + half * a)
        ax.plot([ca - c0, cb - c0], [ra - r0, rb - r0], color=colour, linewidth=2)
        ax.scatter([ca - c0, cb - c0], [ra - r0, rb - r0], color=colour, s=18, marker="s")


def _depth_image(ax, depth, **kw):
    finite = depth[np.isfinite(depth)]
    lo, hi = (np.percentile(finite, [1, 99]) if finite.size else (0, 1))
    ax.imshow(depth, cmap="gray_r", vmin=lo, vmax=hi, **kw)
    ax.set_xticks([])
    ax.set_yticks([])


# ---------------------------------------------------------------------------
# Fig. 1


def find_failure_examples(seed: int = 0, settings: FigureSettings = SETTINGS, labels: Sequence[str] = FIG1_LABELS):
    """Search heaps for one planned grasp per failure label (module docstring).

    Returns a dict label -> (env name, depth (H, W), observation, grasp,
    outcome), missing labels absent, and the number of heaps searched.
    """
    from sfo_repro.planner import plan_grasps
    from sfo_repro.sim.outcome import evaluate

    found: dict[str, tuple] = {}
    searched = 0
    for env in settings.fig1_envs:
        for trial in range(settings.fig1_heaps):
            if all(lbl in found for lbl in labels):
                return found, searched
            scene = _Scene(env, seed, trial)
            searched += 1
            try:
                obs, view = scene.view()
                cands = plan_grasps(obs, scene.env.grippers, trial_rng(seed, trial, "figures/plan"),
                                    segments=view.segments)
                for gname, grasps in cands.items():
                    gripper = scene.env.gripper(gname)
                    for g in grasps:
                        out = evaluate(scene.sim, g, gripper)
                        key = out.failure_mode if not out.success else "success"
                        if key in labels and key not in found:
                            found[key] = (env, obs.depth, obs, g, out)
            finally:
                scene.close()
    return found, searched


def fig1_failure_modes(seed: int = 0, settings: FigureSettings = SETTINGS) -> plt.Figure:
    """Fig. 1 as the simulation sees it: a depth crop around one planned grasp
    per failure label (suction: circle at the contact; jaw: the closing line),
    titled with the label and the environment it was found in."""
    found, searched = find_failure_examples(seed, settings)
    labels = FIG1_LABELS
    cols = 5
    rows = int(np.ceil(len(labels) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(cols * settings.panel_in, rows * settings.panel_in * 1.3))
    half = settings.crop_px // 2
    for ax, label in zip(axes.ravel(), labels):
        if label not in found:
            ax.text(0.5, 0.5, f"{label.replace('_', ' ')}\nnot observed in\n{searched} heaps", ha="center",
                    va="center", fontsize=8, transform=ax.transAxes)
            ax.set_xticks([])
            ax.set_yticks([])
            continue
        env, depth, obs, g, out = found[label]
        r, c = g.pixel
        r0, c0 = max(0, r - half), max(0, c - half)
        crop = depth[r0:r0 + 2 * half, c0:c0 + 2 * half]
        _depth_image(ax, crop)
        _draw_grasp(ax, obs, g, offset=(r0, c0))
        ax.set_title(f"{label.replace('_', ' ')}\n{g.gripper} ({env})", fontsize=8)
    for ax in axes.ravel()[len(labels):]:
        ax.axis("off")
    fig.suptitle(f"Failure labels of the simulated outcome model (depth crops, grasp as planned; seed {seed})",
                 fontsize=9)
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------
# Fig. 2


def _first_failure(scene: _Scene, seed: int, max_steps: int = 30):
    """Markov (the agent loop's decision, :class:`~sfo_repro.agent.Agent`)
    picks until a grasp fails; returns (obs, view, grasp, outcome) of the
    failure, the heap left as it was then. The tie coin is the figures' own
    stream ``figures/plan``."""
    from sfo_repro.agent import Agent
    from sfo_repro.policies import make_policy

    plan_rng = trial_rng(seed, scene.trial, "figures/plan")
    episode = scene.episode
    agent = Agent(make_policy("markov"), scene.env.grippers)
    for _ in range(max_steps):
        if episode.done:
            break
        obs, view = scene.view()
        g = agent.act(view, plan_rng)
        feedback = episode.step(g)
        if feedback is None:
            break
        if not feedback.success:
            return obs, view, g, episode.outcome
        agent.learn(feedback)
    raise RuntimeError("no failure within the step budget")


def fig2_policy_masks(seed: int = 0, env: str = "physical", radius: float = DEFAULT_RADIUS,
                      crop: float = 0.5) -> plt.Figure:
    """Fig. 2 as the simulation sees it: after one failed grasp on a rendered
    ``env`` heap, the pixels each policy blocks for each gripper (red) over
    the depth image: cluster (the whole object), circle (a disc of ``radius``
    for the failed gripper), swap after the failure (only the other gripper,
    only near the failure point) and swap after a second failure there (discs
    for both grippers). ``crop`` : fraction of the image (per side) shown
    around the failure point."""
    from sfo_repro.policies import make_policy
    from sfo_repro.records import Feedback

    scene = None
    for trial in range(5):
        scene = _Scene(env, seed, trial)
        try:
            obs, view, g, out = _first_failure(scene, seed)
            break
        except RuntimeError:
            scene.close()
            scene = None
    if scene is None:
        raise RuntimeError(f"no failure found in 5 heaps of {env}")
    try:
        panels = []
        for name in ("cluster", "circle", "swap"):
            pol = make_policy(name, radius=radius)
            pol.update(Feedback(g, False, view))
            panels.append((f"{name}" + (" (swap try)" if name == "swap" else ""), pol.masks(view)))
            if name == "swap":
                other = pol.pending[1]
                second = dataclasses.replace(g, gripper=other)
                pol.update(Feedback(second, False, view))
                panels.append(("swap (after 2nd failure)", pol.masks(view)))
        grippers = scene.env.gripper_names
        fig, axes = plt.subplots(len(grippers), len(panels), figsize=(len(panels) * 2.8, len(grippers) * 2.6))
        r, c = g.pixel
        h, w = obs.depth.shape
        # a window around the failure, so that a disc of a few pixels shows
        hr, hc = max(8, int(h * crop) // 2), max(8, int(w * crop) // 2)
        r0, c0 = int(np.clip(r - hr, 0, max(0, h - 2 * hr))), int(np.clip(c - hc, 0, max(0, w - 2 * hc)))
        win = (slice(r0, r0 + 2 * hr), slice(c0, c0 + 2 * hc))
        for j, (title, masks) in enumerate(panels):
            for i, gname in enumerate(grippers):
                ax = axes[i, j]
                _depth_image(ax, obs.depth[win])
                m = masks.get(gname)
                if m is not None and m.any():
                    overlay = np.zeros((*m.shape, 4))
                    overlay[m] = (1.0, 0.15, 0.15, 0.6)
                    ax.imshow(overlay[win])
                ax.scatter([c - c0], [r - r0], marker="+", color="yellow", s=30, linewidths=1)
                if i == 0:
                    ax.set_title(title, fontsize=9)
                if j == 0:
                    ax.set_ylabel(f"blocked for {gname}", fontsize=8)
        fig.suptitle(f"Masks (red = blocked) after {g.gripper} failed ({out.failure_mode}) at the yellow +; env {env}, r = {radius} m",
                     fontsize=9)
        fig.tight_layout()
        return fig
    finally:
        scene.close()


# ---------------------------------------------------------------------------
# Figs. 3 and 4: meshes


def _draw_mesh(ax, vertices, faces, colour=(0.55, 0.65, 0.85), max_faces: int = SETTINGS.max_faces):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    faces = np.asarray(faces)
    if len(faces) > max_faces:
        faces = faces[:: int(np.ceil(len(faces) / max_faces))]
    tri = np.asarray(vertices)[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    light = np.array([0.4, -0.5, 0.75])
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
    col = np.clip(np.asarray(colour)[None, :] * shade[:, None], 0, 1)
    ax.add_collection3d(Poly3DCollection(tri, facecolors=col, edgecolors="none"))
    lo, hi = tri.reshape(-1, 3).min(0), tri.reshape(-1, 3).max(0)
    mid, span = (lo + hi) / 2, (hi - lo).max() / 2
    for setter, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
        setter(m - span, m + span)
    ax.set_axis_off()


def _camera_view(sim, obj, crop_m: float = 0.12):
    """Depth crop (metres) of ``obj`` dropped alone into the bin of ``sim``
    and settled: what the camera sees of it."""
    from sfo_repro.sim.camera import camera_pose

    sim.reset_world()
    uid = sim.spawn(obj, (0.0, 0.0, 0.12), (0.0, 0.0, 0.0, 1.0), 1)
    sim.settle([uid], 2000)
    obs = sim.observe()
    pos, _ = sim.body_pose(uid)
    row, col = _pixel_of(obs, pos)
    pose = camera_pose(sim.settings)
    dist = float(np.linalg.norm(pose[:3, 3] - np.asarray(pos)))
    half = int(np.ceil(0.5 * crop_m * obs.intrinsics.fx / dist))
    r0, c0 = int(round(row)) - half, int(round(col)) - half
    d = obs.depth
    return d[max(r0, 0): r0 + 2 * half, max(c0, 0): c0 + 2 * half]


def fig3_egad_levels(levels: Sequence[int] = SETTINGS.fig3_levels, per_level: int = SETTINGS.fig3_per_level,
                     settings: FigureSettings = SETTINGS) -> plt.Figure:
    """Fig. 3: objects of our ``egad`` set (EGAD's method: evolved CPPN
    shapes) at the given geometric complexity levels, each twice: as the
    simulated camera sees it (depth image of the object dropped alone into
    the bin) and as its mesh. A level absent from the set shows the nearest
    level's objects (the titles give the actual level, the difficulty cell,
    0 = EGAD's hardest row, and q75)."""
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.sim import Simulator

    objs = load_object_set("egad", progress=False).objects
    lv = np.array([o.complexity_level if o.complexity_level is not None else -99 for o in objs])
    fig = plt.figure(figsize=(2 * per_level * settings.panel_in * 0.8, len(levels) * settings.panel_in))
    with Simulator() as sim:
        for i, level in enumerate(levels):
            order = np.argsort(np.abs(lv - level), kind="stable")[:per_level]
            for j, k in enumerate(order):
                o = objs[int(k)]
                base = i * 2 * per_level + 2 * j
                ax = fig.add_subplot(len(levels), 2 * per_level, base + 1)
                crop = _camera_view(sim, o)
                finite = crop[np.isfinite(crop)]
                ax.imshow(crop, cmap="gray_r", vmin=finite.min(), vmax=finite.max(), interpolation="nearest")
                ax.set_xticks([])
                ax.set_yticks([])
                cell = o.extra.get("difficulty_cell")
                ax.set_title(f"{o.name}: level {o.complexity_level} (asked {level})\n"
                             f"camera; difficulty cell {cell}, q75 {o.difficulty:.4f}", fontsize=6)
                ax = fig.add_subplot(len(levels), 2 * per_level, base + 2, projection="3d")
                _draw_mesh(ax, o.vertices, o.faces, max_faces=max(settings.max_faces, len(o.faces)))
                ax.set_title(f"mesh ({len(o.faces)} faces, {len(o.parts)} convex parts)", fontsize=6)
    fig.suptitle("EGAD-method objects (evolved CPPNs) by geometric complexity level: camera view and mesh",
                 fontsize=9)
    fig.tight_layout()
    return fig


def fig4_physical_objects(settings: FigureSettings = SETTINGS) -> plt.Figure:
    """Fig. 4: the 12 objects of the ``physical`` environment (set ids
    :data:`sfo_repro.sim.PHYSICAL_OBJECT_IDS`): the porous ones (gripper-type
    SFOs: suction always fails) in orange, the placement-coded ones in blue."""
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.sim import PHYSICAL_OBJECT_IDS, PHYSICAL_POROUS_IDS

    objs = load_object_set("sfo", progress=False).objects
    fig = plt.figure(figsize=(6 * settings.panel_in * 0.8, 2 * settings.panel_in))
    for n, oid in enumerate(PHYSICAL_OBJECT_IDS):
        o = objs[oid]
        porous = oid in PHYSICAL_POROUS_IDS
        ax = fig.add_subplot(2, 6, n + 1, projection="3d")
        _draw_mesh(ax, o.vertices, o.faces, colour=(0.95, 0.6, 0.25) if porous else (0.45, 0.6, 0.9),
                   max_faces=settings.max_faces)
        ax.set_title(f"{o.name}\n{'porous (type SFO)' if porous else 'placement-coded'}", fontsize=7)
    fig.suptitle("The 12 objects of the simulated 'physical' environment (left: porous, right: placement-coded)",
                 fontsize=9)
    fig.tight_layout()
    return fig
