"""CALVIN's evaluation chains: the start states, the sampling method and its check values."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from susie_bench.tasks.calvin import TASKS, TASKS_BY_NAME, eval_sequences, initial_states, is_valid_chain
from susie_bench.tasks.calvin import chains

FIRST_STATE = {"led": 1, "lightbulb": 1, "slider": "left", "drawer": "open", "red_block": "slider_left",
               "blue_block": "table", "pink_block": "slider_right", "grasped": 0}
FIRST_CHAIN = ("rotate_blue_block_right", "move_slider_right", "lift_red_block_slider",
               "place_in_slider", "turn_off_lightbulb")


def calvin_reference(n: int) -> list[tuple[dict, tuple[str, ...]]]:
    """CALVIN's procedure written out plainly with numpy's *global* legacy RNG (slow)."""
    states = initial_states()
    counts = list(map(len, np.array_split(range(n), len(states))))
    assert counts == chains.chains_per_state(n)
    names = [task.name for task in TASKS]
    results = []
    for seed, (state, count) in enumerate(zip(states, counts)):
        np.random.seed(seed)
        found = []
        while len(found) < count:
            chain = tuple(str(name) for name in np.random.choice(names, size=5, replace=False))
            if is_valid_chain(state, chain):
                found.append(chain)
        results += found
    np.random.seed(0)
    pairs = list(zip(np.repeat(states, counts), results))
    np.random.shuffle(pairs)
    return [(dict(state), chain) for state, chain in pairs]


def test_initial_states():
    states = initial_states()
    assert len(states) == 192
    assert len({tuple(s.items()) for s in states}) == 192
    assert states[0] == {"led": 0, "lightbulb": 0, "slider": "right", "drawer": "closed",
                         "red_block": "table", "blue_block": "table", "pink_block": "slider_right",
                         "grasped": 0}
    for state in states:
        places = [state[b] for b in ("red_block", "blue_block", "pink_block")]
        assert places.count("table") in (1, 2)
        assert places.count("slider_left") <= 1 and places.count("slider_right") <= 1
        assert state["grasped"] == 0


def test_check_values():
    sequences = eval_sequences(1000)
    assert len(sequences) == 1000
    firsts = Counter(chain[0] for _, chain in sequences)
    assert firsts.most_common(3) == [("open_drawer", 115), ("move_slider_right", 87),
                                     ("move_slider_left", 64)]
    assert sequences[0] == (FIRST_STATE, FIRST_CHAIN)


def test_every_chain_is_valid():
    for state, chain in eval_sequences():
        assert len(chain) == 5 and len(set(chain)) == 5
        assert len({TASKS_BY_NAME[name].category for name in chain}) == 5
        assert is_valid_chain(state, chain)
        assert all(isinstance(name, str) for name in chain)


def test_chains_per_state():
    per_state = Counter(tuple(state.items()) for state, _ in eval_sequences())
    states = initial_states()
    assert [per_state[tuple(s.items())] for s in states] == [6] * 40 + [5] * 152


def test_results_are_copies():
    first = eval_sequences()
    first[0][0]["led"] = "changed"
    first.clear()
    assert eval_sequences()[0] == (FIRST_STATE, FIRST_CHAIN)


def test_batched_draws_equal_legacy_choice():
    rng, reference = np.random.RandomState(7), np.random.RandomState(7)
    batch = chains._legacy_choice_batch(rng, 500)
    expected = np.array([reference.choice(len(TASKS), size=5, replace=False) for _ in range(500)])
    np.testing.assert_array_equal(batch, expected)
    assert rng.randint(2**31) == reference.randint(2**31)  # the stream is left at the same place


def test_global_rng_left_alone():
    np.random.seed(123)
    expected = np.random.random_sample(3)
    np.random.seed(123)
    chains.generate_sequences(3)
    eval_sequences(1000)
    np.testing.assert_array_equal(np.random.random_sample(3), expected)


def test_generation_equals_calvins_procedure():
    # Few chains keep the plain reference quick: one chain each for the first 3 states.
    assert chains.generate_sequences(3) == calvin_reference(3)


def test_bundled_chains_regenerate():
    """Undo the final shuffle of the bundled 1000 and re-sample a few states' chains."""
    bundled = eval_sequences(1000)
    order = np.arange(1000)
    np.random.RandomState(0).shuffle(order)  # bundled[k] is the order[k]-th unshuffled pair
    unshuffled = [None] * 1000
    for k, pair in zip(order, bundled):
        unshuffled[k] = pair
    states = initial_states()
    counts = chains.chains_per_state(1000)
    assert counts == [6] * 40 + [5] * 152
    assert [state for state, _ in unshuffled] == [s for s, c in zip(states, counts) for _ in range(c)]

    starts = np.cumsum([0] + counts)
    for seed in (0, 39, 40, 117, 191):
        fresh = chains._chains_for_state(states[seed], counts[seed], seed)
        assert [chain for _, chain in unshuffled[starts[seed]: starts[seed + 1]]] == fresh


def test_bad_n():
    for n in (0, -5, 2.5, True, "10"):
        with pytest.raises(ValueError, match="positive integer"):
            eval_sequences(n)


@pytest.mark.slow  # about 30 s
def test_bundled_file_equals_fresh_generation():
    assert chains.generate_sequences(1000) == eval_sequences(1000)


@pytest.mark.slow  # 2 to 4 minutes: CALVIN's procedure in plain Python
def test_bundled_file_equals_calvins_procedure():
    assert calvin_reference(1000) == eval_sequences(1000)


@pytest.mark.parametrize("n", [1, 3, pytest.param(193, marks=pytest.mark.slow),
                               pytest.param(232, marks=pytest.mark.slow), pytest.param(999, marks=pytest.mark.slow)])
def test_fewer_chains_come_from_the_bundled_file(n):
    """n <= 1000 is derived from the bundled 1000 without sampling; it equals a fresh draw."""
    assert eval_sequences(n) == chains.generate_sequences(n)


def test_hundred_chains_without_sampling(monkeypatch):
    monkeypatch.setattr(chains, "_chains_for_state", None)  # sampling would fail
    chains._cached.cache_clear()
    assert len(eval_sequences(100)) == 100 and len(eval_sequences(1000)) == 1000
