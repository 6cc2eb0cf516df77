"""Seeds. One root seed per run; every trial's generators derive from it and
the trial index through :class:`numpy.random.SeedSequence`, so a trial's
randomness does not depend on which worker ran it or in which order.

Streams inside a trial are named ("heap", "coding", "noise/markov", ...);
a name maps to a stable integer through CRC32, never through Python's
salted ``hash``.
"""

from __future__ import annotations

import zlib

import numpy as np


def stream_key(name: str) -> int:
    """Stable 32-bit key for a stream name."""
    return zlib.crc32(name.encode("utf-8"))


def trial_seed_sequence(root_seed: int, trial: int) -> np.random.SeedSequence:
    """The seed sequence of trial ``trial`` of a run with ``root_seed``."""
    if root_seed < 0 or trial < 0:
        raise ValueError(f"seeds and trial indices must be >= 0 (got {root_seed}, {trial})")
    return np.random.SeedSequence(entropy=root_seed, spawn_key=(trial,))


def trial_rng(root_seed: int, trial: int, stream: str) -> np.random.Generator:
    """Generator for one named stream of one trial.

    The same ``(root_seed, trial, stream)`` always gives the same numbers;
    different streams are independent.
    """
    base = trial_seed_sequence(root_seed, trial)
    seq = np.random.SeedSequence(entropy=base.entropy, spawn_key=(*base.spawn_key, stream_key(stream)))
    return np.random.default_rng(seq)


def as_generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    """Accept a generator or an integer seed (for interactive use); ``None`` is
    refused because an unseeded call would not be reproducible."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None:
        raise ValueError("a generator or integer seed is required (no global randomness)")
    return np.random.default_rng(int(rng))
