"""One bin-picking episode: the one loop between the world and the agent.

As Gymnasium's ``Env`` and ravens' ``Environment``: :meth:`Episode.reset`
loads a heap and returns the first view, :meth:`Episode.step` executes one
grasp and returns what the robot learns from it. The agent loop
(:func:`sfo_repro.agent.run_episode`), written once, drives it for the trial
runner, the planner's calibration, the physical set's selection, the figures,
the perception report, the benchmark and the tests.

The episode owns every random stream of an attempt (:meth:`reset` takes the
run's root seed and the trial index) and the paper's three end rules
(:attr:`done`, :attr:`end_reason`): (a) every object picked, ``cleared``;
(b) no grasp, ``no_grasp`` (:meth:`step` with ``None``); (c)
``max_failures`` failures in a row, ``max_failures``.

What the agent sees is a :class:`~sfo_repro.records.StepView` (the
perception's segments of the current observation) and the planner's
:class:`~sfo_repro.planner.PlannerScene` of the same observation
(:attr:`Episode.scene`); what it learns from an attempt is a
:class:`~sfo_repro.records.Feedback` (success, the grasp, the view), never
the simulator's failure label. The simulator's truth about the last attempt
(:attr:`Episode.outcome`, an :class:`~sfo_repro.records.Outcome`) is for the
attempt log only.

Streams: execution noise comes from ``trial_rng(seed, trial, "exec")``,
drawn in attempt order, so attempt *n* of every policy on a heap uses the
same numbers while their histories agree (common random numbers); the
agent's tie coin for attempt *n* from ``plan/<n>`` (:meth:`plan_rng`). The
heap itself comes from the scenario's streams ``heap`` and ``coding``
(:func:`sfo_repro.run.trial.make_heap`), before the episode starts.

The observation and its planner scene are made once per heap state: after a
failed grasp that moved nothing the view is reused (``reuse_scene``; False
re-observes every step, the naive mode of ``sfo-repro bench``, with the same
results). The world is observed again when it changed (a success, or a failed
grasp whose contact moved objects: ``sim.version``) and before every attempt
when the camera is noisy (``sim.noisy``, the robot worlds' depth noise), whose
image for attempt *n* comes from ``trial_rng(seed, trial, "depth/<n>")``.
"""

from __future__ import annotations

import time

from sfo_repro.environments import EnvSpec
from sfo_repro.records import Feedback, Grasp, Outcome, StepView
from sfo_repro.rng import trial_rng

#: The paper's rule (c): a trial ends after this many failures in a row.
MAX_FAILURES = 20


class Episode:
    """A heap being picked by one policy.

    sim : a :class:`~sfo_repro.sim.world.Simulator` (one pybullet client).
    env : the environment (grippers, coding).
    objects : the object models the heap's ids refer to.
    perception : an ``oracle`` or ``estimated`` perception (reset here).
    planner : the planner's settings (:class:`~sfo_repro.planner.PlannerSettings`).
    max_failures : rule (c).
    reuse_scene : observe and prepare once per heap state (see the module docstring).
    perf : ``None``, or a dict accumulating wall seconds under ``"load"``
        (rebuilding the heap's world) and ``"observe"`` (observation,
        planner preparation and perception).
    exec_stream : the name of the execution-noise stream (``"exec"``; the
        figures use their own, so they never share numbers with a run).
    """

    def __init__(self, sim, env: EnvSpec, objects, *, perception, planner=None, max_failures: int = MAX_FAILURES,
                 reuse_scene: bool = True, perf: dict | None = None, exec_stream: str = "exec"):
        from sfo_repro.planner import PlannerSettings

        if max_failures < 1:
            raise ValueError("max_failures must be >= 1")
        self.sim = sim
        self.env = env
        self.objects = objects
        self.perception = perception
        self.planner = PlannerSettings() if planner is None else planner
        self.max_failures = int(max_failures)
        self.reuse_scene = reuse_scene
        self.perf = perf
        self.exec_stream = exec_stream
        self.seed: int | None = None
        self.trial: int | None = None
        self.heap = None
        self.outcome: Outcome | None = None
        self.end_reason: str | None = None
        self._view: StepView | None = None
        self._exec_rng = None
        self._attempts = 0
        self._streak = 0
        self._seen = None  # sim.version at the last observation

    # ------------------------------------------------------------ the loop

    def reset(self, heap, seed: int, trial: int) -> StepView:
        """Load ``heap`` into the world as trial ``trial`` of root ``seed``
        (its streams), forget the perception's tracks and return the first view."""
        t0 = time.perf_counter()
        self.sim.load(heap, self.objects)
        self._add("load", t0)
        self.heap = heap
        self.seed, self.trial = int(seed), int(trial)
        self.perception.reset()
        self._exec_rng = trial_rng(self.seed, self.trial, self.exec_stream)
        self.outcome = None
        self.end_reason = None if self.remaining else "cleared"
        self._attempts = self._streak = 0
        self._view = None
        return self.view

    def plan_rng(self):
        """The next attempt's stream ``plan/<n>``: the agent's tie coin."""
        return trial_rng(self.seed, self.trial, f"plan/{self._attempts + 1}")

    def step(self, grasp: Grasp | None) -> Feedback | None:
        """Execute ``grasp``; the world changes only if it succeeds (the
        picked object leaves the bin, the rest re-settle). ``None`` (the agent
        found no grasp) ends the episode by rule (b) and returns ``None``."""
        if self.heap is None:
            raise RuntimeError("Episode.step before reset")
        if self.done:
            raise RuntimeError(f"Episode.step after the episode ended ({self.end_reason})")
        if grasp is None:
            self.end_reason = "no_grasp"
            return None
        view = self.view
        outcome = self.sim.execute(grasp, self.env.gripper(grasp.gripper), self._exec_rng)
        self.outcome = outcome
        self._attempts += 1
        self._streak = 0 if outcome.success else self._streak + 1
        if outcome.success or not self.reuse_scene or self.sim.version != self._seen or self.sim.noisy:
            self._view = None  # the world or the image changed
        if self._streak >= self.max_failures:
            self.end_reason = "max_failures"
        elif not self.remaining:
            self.end_reason = "cleared"
        return Feedback(grasp=grasp, success=bool(outcome.success), view=view)

    def stop(self, reason: str) -> None:
        """End the episode early (a caller that looks at the heap part-way)."""
        self.end_reason = reason

    @property
    def done(self) -> bool:
        return self.end_reason is not None

    @property
    def attempts(self) -> int:
        return self._attempts

    # ------------------------------------------------------------ what the agent sees

    @property
    def view(self) -> StepView:
        """The perception's view of the current heap state, with the
        planner's preparation of the same observation (``view.scene``)."""
        if self._view is None:
            self._observe()
        return self._view

    @property
    def scene(self):
        """The planner's preparation of the current observation."""
        return self.view.scene

    @property
    def remaining(self) -> int:
        """Objects still in the bin."""
        return len(self.sim.remaining)

    @property
    def grippers(self) -> tuple[str, ...]:
        return self.env.gripper_names

    def _observe(self) -> None:
        import dataclasses

        from sfo_repro.planner import prepare

        t0 = time.perf_counter()
        noise = trial_rng(self.seed, self.trial, f"depth/{self._attempts + 1}") if self.sim.noisy else None
        obs = self.sim.observe(noise)
        self._seen = self.sim.version
        scene = prepare(obs, self.planner)
        view = self.perception.view(obs, self.heap.object_ids, self.env.gripper_names, scene=scene)
        self._view = dataclasses.replace(view, scene=scene)
        self._add("observe", t0)

    def _add(self, key: str, t0: float) -> None:
        if self.perf is not None:
            self.perf[key] = self.perf.get(key, 0.0) + time.perf_counter() - t0
