"""CALVIN's symbolic world state and the (condition, effect) rules tasks are made of.

A symbolic state is a plain dict, e.g. ``{"led": 1, "lightbulb": 0, "slider": "left",
"drawer": "open", "red_block": "table", "blue_block": "slider_right", "pink_block":
"drawer", "grasped": 0}``. The long-horizon evaluation uses it to decide which instruction
may follow which; it never looks at physics.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Union

from susie_bench.envs.calvin.geometry import BLOCK_NAMES

Value = Union[int, str]
SymbolicState = dict[str, Value]

BLOCK_PLACES: tuple[str, ...] = (
    "table", "slider_left", "slider_right", "drawer", "grasped", "stacked_top", "stacked_bottom",
)
# Every key of a symbolic state and the values it may take.
STATE_VALUES: dict[str, tuple[Value, ...]] = {
    "led": (0, 1),
    "lightbulb": (0, 1),
    "slider": ("left", "right"),
    "drawer": ("open", "closed"),
    **{block: BLOCK_PLACES for block in BLOCK_NAMES},
    "grasped": (0, 1),
}


def check_state(state: Mapping[str, Value]) -> None:
    """Raise ValueError unless ``state`` has exactly the keys of STATE_VALUES, each legal."""
    missing = [key for key in STATE_VALUES if key not in state]
    unknown = [key for key in state if key not in STATE_VALUES]
    if missing or unknown:
        raise ValueError(f"bad symbolic state keys: missing {missing}, unknown {unknown}")
    bad = {key: state[key] for key, allowed in STATE_VALUES.items() if state[key] not in allowed}
    if bad:
        allowed = {key: STATE_VALUES[key] for key in bad}
        raise ValueError(f"bad symbolic state values {bad}; allowed: {allowed}")


@dataclass(frozen=True)
class Rule:
    """One way a task can act: if every condition holds, the effect overwrites the state.

    ``condition`` pairs a state key with the values it may have; ``effect`` pairs a key with
    its new value. Both are tuples of pairs so rules (and the tasks holding them) are hashable.
    """

    condition: tuple[tuple[str, tuple[Value, ...]], ...]
    effect: tuple[tuple[str, Value], ...]

    @classmethod
    def of(
        cls, condition: Mapping[str, Value | tuple[Value, ...]], effect: Mapping[str, Value]
    ) -> Rule:
        """Build a rule from dicts; a single condition value means "exactly this value"."""
        pairs = tuple(
            (key, allowed if isinstance(allowed, tuple) else (allowed,))
            for key, allowed in condition.items()
        )
        return cls(condition=pairs, effect=tuple(effect.items()))

    def holds(self, state: Mapping[str, Value]) -> bool:
        return all(state[key] in allowed for key, allowed in self.condition)

    def apply(self, state: Mapping[str, Value]) -> SymbolicState:
        return {**state, **dict(self.effect)}
