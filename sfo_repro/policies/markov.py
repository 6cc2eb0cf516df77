"""The Markov policy: Dex-Net 4.0's rule, the best predicted grasp over all
grippers at every step, from the current observation alone."""

from __future__ import annotations

from sfo_repro.policies.base import Policy


class MarkovPolicy(Policy):
    """Remembers nothing: :meth:`state` is always ``{}``."""

    name = "markov"
