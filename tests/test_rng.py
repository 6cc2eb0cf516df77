import numpy as np
import pytest

from sfo_repro.rng import as_generator, stream_key, trial_rng, trial_seed_sequence


def test_same_trial_and_stream_give_identical_numbers():
    a = trial_rng(7, 3, "heap").random(5)
    b = trial_rng(7, 3, "heap").random(5)
    assert np.array_equal(a, b)


def test_streams_trials_and_roots_are_distinct():
    draws = {
        (root, trial, stream): trial_rng(root, trial, stream).integers(0, 2**63, size=2).tobytes()
        for root in (0, 1)
        for trial in (0, 1, 2)
        for stream in ("heap", "coding", "noise/markov")
    }
    assert len(set(draws.values())) == len(draws)


def test_trial_seed_comes_from_root_and_index_only():
    seq = trial_seed_sequence(11, 4)
    assert seq.entropy == 11 and seq.spawn_key == (4,)


def test_stream_key_is_stable_across_processes():
    # CRC32 of b"heap", fixed forever: a change here changes every simulated number
    assert stream_key("heap") == 0xBD2922E1


def test_negative_seed_rejected():
    with pytest.raises(ValueError):
        trial_seed_sequence(-1, 0)


def test_as_generator_refuses_none():
    with pytest.raises(ValueError):
        as_generator(None)
    assert isinstance(as_generator(3), np.random.Generator)
