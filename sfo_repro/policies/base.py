"""What every policy shares: the per-step view it is given and the interface
the trial runner calls.

A step of a trial (:func:`sfo_repro.run.trial.run_trial` drives it through an
:class:`~sfo_repro.episode.Episode`)::

    masks = policy.masks(view)               # what each gripper may not grasp now
    candidates = planner(view, masks)        # ranked grasps per gripper
    if no candidate at all and policy.relax(): re-plan with the relaxed masks
    grasp = policy.choose(candidates, grippers, rng)  # None -> the trial ends ("no grasp")
    feedback = episode.step(grasp)           # success, the grasp, the view: what a robot knows
    policy.update(feedback)                  # the only place memory changes

A policy never sees the simulator's failure label or which object the
gripper touched: :class:`~sfo_repro.records.Feedback` does not carry them.

A policy's memory is its visible state (:meth:`Policy.state`); the Markov
policy's state is always empty.
"""

from __future__ import annotations

import numpy as np

from sfo_repro.records import Feedback, Grasp, StepView

__all__ = ["Feedback", "Policy", "StepView", "best_grasp"]


def best_grasp(candidates: dict[str, list[Grasp]], grippers: tuple[str, ...],
               rng: np.random.Generator | None = None) -> Grasp | None:
    """Highest predicted quality over all grippers (Dex-Net 4.0's rule).

    Within one gripper the planner's own ranking decides (its first
    candidate of the top quality). Between grippers whose best grasps have
    exactly the same quality, a fair coin decides: one ``rng.random()`` ``u``
    picks tied gripper ``floor(u k)`` of the ``k`` tied ones (in ``grippers``
    order). Exactly one number is drawn per call, tie or not, so that the
    stream stays aligned across policies (common random numbers: attempt
    ``n`` of every policy on a heap draws the same ``u``).

    Why a coin and not list order: two identical grippers (the paper's two
    suction cups) give identical candidates on an unchanged heap, so with
    list order the first cup would take every tie and, on the objects it
    cannot grasp, fail for ever; the paper's Markov MSL of 3 in ``type``
    needs identical grippers to be exchangeable (environment.md, "Policies").

    rng : the attempt's generator. ``None`` keeps list order; only for
        illustrations that show one heap state, never in a trial.
    """
    best_per: list[Grasp] = []
    for name in grippers:
        top = None
        for g in candidates.get(name, ()):
            if top is None or g.quality > top.quality:
                top = g
        if top is not None:
            best_per.append(top)
    u = None if rng is None else float(rng.random())  # drawn before any early return
    if not best_per:
        return None
    q = max(g.quality for g in best_per)
    tied = [g for g in best_per if g.quality == q]
    if len(tied) == 1 or u is None:
        return tied[0]
    return tied[min(int(u * len(tied)), len(tied) - 1)]


class Policy:
    """Base class. Subclasses override what they remember."""

    name = "base"

    def reset(self) -> None:
        """Start a new heap (trial). Per-heap memory is cleared here."""

    def masks(self, view: StepView) -> dict[str, np.ndarray]:
        """Blocked pixels per gripper (absent key = nothing blocked)."""
        return {}

    def relax(self) -> bool:
        """Called when the masks leave no grasp at all. Return True if the
        policy loosened its masks and the step should be planned again."""
        return False

    def choose(self, candidates: dict[str, list[Grasp]], grippers: tuple[str, ...],
               rng: np.random.Generator) -> Grasp | None:
        """The grasp to execute (None = no grasp): :func:`best_grasp`, ties
        between grippers broken by one draw of ``rng``, the attempt's
        generator (``plan/<n>`` in the runner)."""
        return best_grasp(candidates, grippers, rng)

    def update(self, feedback: Feedback) -> None:
        """Learn from the attempt just made (what a robot knows of it)."""

    def state(self) -> dict:
        """The policy's memory, as plain data (for logs and figures)."""
        return {}

    def params(self) -> dict:
        """The policy's constants, recorded in every log row."""
        return {}
