"""CALVIN's long-horizon evaluation chains, sampled exactly as CALVIN samples them.

CALVIN (``calvin_agent.evaluation.multistep_sequences.get_sequences``) splits the chains over
the 192 start states, seeds numpy's legacy global RNG with each state's index, draws 5
distinct tasks with ``np.random.choice`` until enough valid chains came up, and finally
shuffles all (state, chain) pairs once with the seed 0. This module draws the very same
numbers from ``np.random.RandomState`` instances, so the caller's global RNG is untouched,
and checks the draws in bulk, since about 46,000 draws are needed per state.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from functools import lru_cache
from importlib import resources
from itertools import product
from pathlib import Path

import numpy as np

from susie_bench.envs.calvin.geometry import BLOCK_NAMES
from susie_bench.tasks.calvin.symbolic import STATE_VALUES, SymbolicState, Value
from susie_bench.tasks.calvin.tasks import TASKS, TASKS_BY_NAME

CHAIN_LENGTH = 5
_DRAWS_PER_BATCH = 16384
_CATEGORIES = np.array([task.category for task in TASKS])

# CALVIN's enumeration order: the last key varies fastest.
_START_VALUES: dict[str, tuple[Value, ...]] = {
    "led": (0, 1),
    "lightbulb": (0, 1),
    "slider": ("right", "left"),
    "drawer": ("closed", "open"),
    **{block: ("table", "slider_right", "slider_left") for block in BLOCK_NAMES},
    "grasped": (0,),
}


def initial_states() -> list[SymbolicState]:
    """The 192 start states, in CALVIN's order: one or two blocks on the table and at most
    one on each half of the slider, nothing grasped."""
    states = []
    for values in product(*_START_VALUES.values()):
        state = dict(zip(_START_VALUES, values))
        places = [state[block] for block in BLOCK_NAMES]
        if (
            places.count("table") in (1, 2)
            and places.count("slider_left") <= 1
            and places.count("slider_right") <= 1
        ):
            states.append(state)
    return states


def is_valid_chain(state: Mapping[str, Value], chain: Iterable[str]) -> bool:
    """CALVIN's test: all categories differ and each step has exactly one applicable rule."""
    chain = tuple(chain)
    categories = [TASKS_BY_NAME[name].category for name in chain]
    if len(set(categories)) != len(categories):
        return False
    for name in chain:
        outcomes = TASKS_BY_NAME[name].next_states(state)
        if len(outcomes) != 1:
            return False
        state = outcomes[0]
    return True


def _key(state: Mapping[str, Value]) -> tuple[Value, ...]:
    return tuple(state[key] for key in STATE_VALUES)


@lru_cache(maxsize=1)
def _state_graph() -> tuple[dict[tuple, int], np.ndarray]:
    """Number every state reachable from the start states; ``table[s, t]`` is the state task
    ``t`` leads to from state ``s``, or -1 where it has no single outcome. The table ends with
    an all -1 row, so looking up the "state" -1 stays at -1."""
    starts = initial_states()
    index: dict[tuple, int] = {}
    rows: list[list[int]] = []
    states: list[SymbolicState] = []

    def number(state: SymbolicState) -> int:
        if _key(state) not in index:
            index[_key(state)] = len(states)
            states.append(state)
        return index[_key(state)]

    for state in starts:
        number(state)
    while len(rows) < len(states):  # breadth first: states are numbered as they are found
        state = states[len(rows)]
        row = []
        for task in TASKS:
            outcomes = task.next_states(state)
            row.append(number(outcomes[0]) if len(outcomes) == 1 else -1)
        rows.append(row)
    rows.append([-1] * len(TASKS))
    return index, np.array(rows, dtype=np.int64)


def _legacy_choice_batch(rng: np.random.RandomState, draws: int) -> np.ndarray:
    """``draws`` successive ``rng.choice(len(TASKS), CHAIN_LENGTH, replace=False)`` results.

    Legacy ``choice`` without replacement is ``permutation(k)[:size]``, a Fisher-Yates
    shuffle that takes ``j`` uniform in ``[0, i]`` for ``i = k-1 .. 1`` by masked rejection
    sampling. Legacy ``randint`` with those bounds consumes the stream in exactly the same
    way, so one call yields every ``j`` of the batch; the swaps are then done column-wise.
    """
    k = len(TASKS)
    upper = np.tile(np.arange(k, 1, -1), draws)  # exclusive bounds i + 1
    swaps = rng.randint(0, upper, dtype=np.int64).reshape(draws, k - 1)
    perms = np.tile(np.arange(k), (draws, 1))
    rows = np.arange(draws)
    for column, i in enumerate(range(k - 1, 0, -1)):
        j = swaps[:, column]
        top = perms[:, i].copy()
        perms[:, i] = perms[rows, j]
        perms[rows, j] = top
    return perms[:, :CHAIN_LENGTH]


def _chains_for_state(state: SymbolicState, count: int, seed: int) -> list[tuple[str, ...]]:
    """The first ``count`` valid chains that CALVIN's draws for the state number ``seed`` give."""
    index, table = _state_graph()
    start = index[_key(state)]
    rng = np.random.RandomState(seed)
    chains: list[tuple[str, ...]] = []
    while len(chains) < count:
        picks = _legacy_choice_batch(rng, _DRAWS_PER_BATCH)
        cats = np.sort(_CATEGORIES[picks], axis=1)
        distinct = np.all(cats[:, 1:] != cats[:, :-1], axis=1)
        state = np.full(len(picks), start)
        for step in range(CHAIN_LENGTH):
            state = table[state, picks[:, step]]
        # Drawing past the quota is harmless: every state has its own freshly seeded RNG.
        for row in picks[distinct & (state >= 0)][: count - len(chains)]:
            chains.append(tuple(TASKS[i].name for i in row))
    return chains


def chains_per_state(n: int) -> list[int]:
    """How CALVIN splits ``n`` chains over the start states (``np.array_split``'s sizes):
    the first ``n % 192`` states get one chain more."""
    _check_count(n)
    base, extra = divmod(int(n), len(initial_states()))
    return [base + (i < extra) for i in range(len(initial_states()))]


def generate_sequences(n: int) -> list[tuple[SymbolicState, tuple[str, ...]]]:
    """Sample CALVIN's ``n`` chains afresh (about 25 s for 1000; see :func:`eval_sequences`)."""
    pairs = [
        (dict(state), chain)
        for seed, (state, count) in enumerate(zip(initial_states(), chains_per_state(n)))
        for chain in _chains_for_state(state, count, seed)
    ]
    np.random.RandomState(0).shuffle(pairs)
    return pairs


# CALVIN's standard 1000 chains ship with the package, as sampling them takes a while (about
# 5 s even for 100: most draws go to finding each state's first chains); every n <= 1000 is
# derived from them. tests/test_chains.py checks the file against generate_sequences(1000).
BUNDLED_COUNT = 1000
_BUNDLED_FILE = "eval_chains_1000.json"


def _read_bundled() -> list[tuple[SymbolicState, tuple[str, ...]]]:
    entries = json.loads(resources.files(__package__).joinpath(_BUNDLED_FILE).read_text("utf-8"))
    return [(entry["state"], tuple(entry["tasks"])) for entry in entries]


def _write_bundled(path: str | Path) -> None:
    """Write ``generate_sequences(BUNDLED_COUNT)`` as the bundled chain file (one per line)."""
    lines = [
        json.dumps({"state": state, "tasks": list(chain)})
        for state, chain in generate_sequences(BUNDLED_COUNT)
    ]
    Path(path).write_text("[\n" + ",\n".join(lines) + "\n]\n", encoding="utf-8")


def _from_bundled(n: int) -> list[tuple[SymbolicState, tuple[str, ...]]]:
    """``generate_sequences(n)`` for ``n <= BUNDLED_COUNT``, taken from the bundled chains.

    Each state's chains are the first valid draws of its own RNG, so the chains of ``n`` are,
    state by state, the first ``chains_per_state(n)[i]`` of the 1000's (never more than those,
    for ``n <= 1000``). Undo the final shuffle of the 1000, take those prefixes, shuffle again.
    """
    bundled = _read_bundled()
    if n == BUNDLED_COUNT:
        return bundled
    order = np.arange(BUNDLED_COUNT)
    np.random.RandomState(0).shuffle(order)  # bundled[k] is the order[k]-th unshuffled pair
    unshuffled: list = [None] * BUNDLED_COUNT
    for k, pair in zip(order, bundled):
        unshuffled[k] = pair
    starts = np.cumsum([0] + chains_per_state(BUNDLED_COUNT))
    pairs = [
        unshuffled[start + k]
        for start, count in zip(starts, chains_per_state(n))
        for k in range(count)
    ]
    np.random.RandomState(0).shuffle(pairs)
    return pairs


@lru_cache(maxsize=8)
def _cached(n: int) -> tuple[tuple[tuple[tuple[str, Value], ...], tuple[str, ...]], ...]:
    pairs = _from_bundled(n) if n <= BUNDLED_COUNT else generate_sequences(n)
    return tuple((tuple(state.items()), chain) for state, chain in pairs)


def eval_sequences(n: int = 1000) -> list[tuple[SymbolicState, tuple[str, ...]]]:
    """CALVIN's ``n`` evaluation chains: (symbolic start state, five task names) pairs.

    Identical to CALVIN's ``get_sequences(n)``; leaves numpy's global RNG as it was. The
    chains for ``n <= 1000`` come from the bundled 1000 (no sampling), larger counts are
    sampled once per process. Every call returns fresh dicts, so callers may modify them.
    """
    _check_count(n)
    return [(dict(state), chain) for state, chain in _cached(int(n))]


def _check_count(n: object) -> None:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")


if __name__ == "__main__":  # regenerate the bundled file: python -m susie_bench.tasks.calvin.chains
    _write_bundled(Path(__file__).with_name(_BUNDLED_FILE))
