"""The agent: the planner and a policy, and the one agent loop.

As ravens' ``Agent`` beside its ``Environment``: the :class:`Agent` is what
acts, the :class:`~sfo_repro.episode.Episode` (world, camera and perception)
is what it acts on. :meth:`Agent.act` takes the episode's view and the
attempt's stream and returns a grasp (or ``None``); :meth:`Agent.learn` takes
the :class:`~sfo_repro.records.Feedback` of the attempt, all the policy is told.

One attempt's decision, in the order the paper describes it (Sec. V): the
policy's masks, the planner's candidates under them (gqcnn's segmask
restriction); when the masks leave no grasp, the policy may relax them
(swap halves its discs) and the planner tries again; the policy then chooses
among the grippers' best candidates, with one draw of the attempt's stream
as its tie coin.

:func:`run_episode` is the loop, written once; the trial runner
(:func:`sfo_repro.run.trial.run_trial`), the planner's calibration
(:mod:`sfo_repro.studies.calibrate`), the physical set's selection, the
figures, the perception report and the benchmark all drive it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from sfo_repro.records import Feedback, Grasp, StepView


class Agent:
    """A policy deciding through the planner.

    policy : a :class:`~sfo_repro.policies.base.Policy` (its memory is its state).
    grippers : the robot's grippers (:attr:`EnvSpec.grippers`), in their fixed order.

    After :meth:`act`, :attr:`candidates` holds the planner's last candidates
    per gripper name (for the attempt log's ``n_candidates`` and the
    calibration's labels).
    """

    def __init__(self, policy, grippers):
        self.policy = policy
        self.grippers = tuple(grippers)
        self.names = tuple(g.name for g in self.grippers)
        self.candidates: dict[str, list[Grasp]] = {}

    @property
    def name(self) -> str:
        return self.policy.name

    def reset(self) -> None:
        """A new heap: the policy forgets what it may not carry over."""
        self.policy.reset()
        self.candidates = {}

    def act(self, view: StepView, rng) -> Grasp | None:
        """The grasp to execute on ``view`` (``None``: no grasp). ``rng`` :
        the attempt's stream (:meth:`Episode.plan_rng`); planning itself is
        deterministic per image, as Dex-Net 4.0's, and does not draw from it."""
        from sfo_repro.planner import plan

        policy = self.policy
        while True:
            candidates = plan(view.scene, self.grippers, rng, masks=policy.masks(view), segments=view.segments)
            if any(candidates.values()) or not policy.relax():
                break
        self.candidates = candidates
        return policy.choose(candidates, self.names, rng)  # the tie coin: one draw of the attempt's stream

    def learn(self, feedback: Feedback) -> None:
        self.policy.update(feedback)


def run_episode(episode, agent: Agent, heap, *, seed: int, trial: int,
                on_act: Callable | None = None, on_step: Callable | None = None,
                stop_after_picks: int | None = None, perf: dict | None = None) -> str:
    """Run ``agent`` on ``heap`` through ``episode`` (trial ``trial`` of root
    ``seed``) until one of the paper's end rules holds; returns the end
    reason (:attr:`Episode.end_reason`).

    on_act(episode, agent, grasp) : called after each decision, before the
        grasp is executed (the world as the agent saw it).
    on_step(episode, agent, grasp, feedback, t0) : called after each executed
        attempt; ``t0`` is when the attempt's decision started (perf_counter).
    stop_after_picks : end with ``"stopped"`` once this many objects have been
        picked (``None``: never); the world is left as the last pick left it.
    perf : ``None``, or a dict accumulating wall seconds under ``"load"``,
        ``"observe"`` (the episode's) and ``"planning"`` (observation,
        perception, masks, planning and choice).
    """
    episode.perf = perf
    episode.reset(heap, seed, trial)
    agent.reset()
    picks = 0
    while not episode.done:
        t0 = time.perf_counter()
        grasp = agent.act(episode.view, episode.plan_rng())
        if perf is not None:
            perf["planning"] = perf.get("planning", 0.0) + time.perf_counter() - t0
        if on_act is not None:
            on_act(episode, agent, grasp)
        feedback = episode.step(grasp)
        if feedback is None:
            break
        agent.learn(feedback)
        if on_step is not None:
            on_step(episode, agent, grasp, feedback, t0)
        picks += feedback.success
        if stop_after_picks is not None and feedback.success and picks >= stop_after_picks:
            episode.stop("stopped")
    return episode.end_reason
