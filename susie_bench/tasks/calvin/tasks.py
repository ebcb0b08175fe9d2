"""The 34 CALVIN tasks: symbolic rules, success test, category and instructions of each."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from itertools import permutations

from susie_bench.envs.calvin.geometry import BLOCK_NAMES
from susie_bench.tasks.calvin.success import (
    Info,
    LiftBlock,
    MoveJoint,
    PlaceBlock,
    PushBlock,
    PushIntoDrawer,
    RotateBlock,
    StackBlock,
    SuccessTest,
    SwitchLight,
    UnstackBlock,
)
from susie_bench.tasks.calvin.symbolic import Rule, SymbolicState, Value, check_state
from susie_bench.tasks.instructions import lookup_task

COLORS = tuple(block.removesuffix("_block") for block in BLOCK_NAMES)  # red, blue, pink
SLIDER_SIDES = ("slider_left", "slider_right")


@dataclass(frozen=True)
class Task:
    """One CALVIN task.

    ``category``: no two tasks of one category appear in an evaluation chain.
    ``rules``: the ways the task can change the symbolic state (see :class:`Rule`).
    ``success_test``: decides success from the env's ``info`` at the start and now.
    """

    name: str
    category: int
    rules: tuple[Rule, ...]
    instructions_train: tuple[str, ...]
    instruction_eval: str
    success_test: SuccessTest

    def success(self, start_info: Info, info: Info) -> bool:
        """Whether the task is done, from the env's ``info`` at the subtask's start and now."""
        return self.success_test(start_info, info)

    def next_states(self, state: Mapping[str, Value]) -> list[SymbolicState]:
        """The state each rule whose condition holds would lead to (CALVIN's ``valid_task``)."""
        check_state(state)
        return [rule.apply(state) for rule in self.rules if rule.holds(state)]


# -- rules --------------------------------------------------------------------------------------
def _block_stays_on_table(block: str) -> tuple[Rule, ...]:
    return (Rule.of({block: "table", "grasped": 0}, {}),)


def _toggle(key: str, before: Value, after: Value) -> tuple[Rule, ...]:
    return (Rule.of({key: before, "grasped": 0}, {key: after}),)


def _lift(block: str, surface: str) -> tuple[Rule, ...]:
    grab = {block: "grasped", "grasped": 1}
    if surface == "table":
        return (Rule.of({block: "table", "grasped": 0}, grab),)
    if surface == "drawer":
        return (Rule.of({block: "drawer", "drawer": "open", "grasped": 0}, grab),)
    # A block on the slider is reachable only on the half the door leaves uncovered.
    return (
        Rule.of({block: "slider_left", "slider": "right", "grasped": 0}, grab),
        Rule.of({block: "slider_right", "slider": "left", "grasped": 0}, grab),
    )


def _place_in_slider() -> tuple[Rule, ...]:
    # CALVIN's rule, kept so the chains match: door right -> slider_right, door left ->
    # slider_left, although the lift rules above treat that half as the covered one.
    return tuple(
        Rule.of(
            {block: "grasped", "slider": door, "grasped": 1},
            {block: f"slider_{door}", "grasped": 0},
        )
        for block in BLOCK_NAMES
        for door in ("right", "left")
    )


def _place_in_drawer() -> tuple[Rule, ...]:
    return tuple(
        Rule.of({block: "grasped", "drawer": "open", "grasped": 1}, {block: "drawer", "grasped": 0})
        for block in BLOCK_NAMES
    )


def _stack() -> tuple[Rule, ...]:
    return tuple(
        Rule.of(
            {top: "grasped", bottom: "table", "grasped": 1},
            {top: "stacked_top", bottom: "stacked_bottom", "grasped": 0},
        )
        for top, bottom in permutations(BLOCK_NAMES, 2)
    )


def _unstack() -> tuple[Rule, ...]:
    return tuple(
        Rule.of(
            {top: "stacked_top", bottom: "stacked_bottom", "grasped": 0},
            {top: "table", bottom: "table"},
        )
        for top, bottom in permutations(BLOCK_NAMES, 2)
    )


def _push_into_drawer() -> tuple[Rule, ...]:
    # Only with the other two blocks out of the way on the slider, as CALVIN has it.
    return tuple(
        Rule.of(
            {
                block: "table",
                **{other: SLIDER_SIDES for other in BLOCK_NAMES if other != block},
                "drawer": "open",
                "grasped": 0,
            },
            {block: "drawer"},
        )
        for block in BLOCK_NAMES
    )


# -- the task list ------------------------------------------------------------------------------
def _read_sentences(filename: str) -> dict[str, list[str]]:
    return json.loads(resources.files(__package__).joinpath(filename).read_text("utf-8"))


def _build_tasks() -> tuple[Task, ...]:
    """All tasks in CALVIN's order, which the evaluation's chain sampling depends on."""
    specs: list[tuple[str, int, tuple[Rule, ...], SuccessTest]] = []
    for color, block in zip(COLORS, BLOCK_NAMES):
        for direction in ("right", "left"):
            specs.append((f"rotate_{color}_block_{direction}", 1, _block_stays_on_table(block),
                          RotateBlock(block, direction)))
    for color, block in zip(COLORS, BLOCK_NAMES):
        for direction in ("right", "left"):
            specs.append((f"push_{color}_block_{direction}", 1, _block_stays_on_table(block),
                          PushBlock(block, direction)))
    specs += [
        ("move_slider_left", 2, _toggle("slider", "right", "left"), MoveJoint("slider", 0.15)),
        ("move_slider_right", 2, _toggle("slider", "left", "right"), MoveJoint("slider", -0.15)),
        ("open_drawer", 3, _toggle("drawer", "closed", "open"), MoveJoint("drawer", 0.12)),
        ("close_drawer", 3, _toggle("drawer", "open", "closed"), MoveJoint("drawer", -0.12)),
    ]
    lift_categories = {"table": 4, "slider": 5, "drawer": 6}
    lift_rises = {"table": 0.05, "slider": 0.03, "drawer": 0.05}
    for color, block in zip(COLORS, BLOCK_NAMES):
        for surface, category in lift_categories.items():
            specs.append((f"lift_{color}_block_{surface}", category, _lift(block, surface),
                          LiftBlock(block, surface, lift_rises[surface])))
    specs += [
        ("place_in_slider", 7, _place_in_slider(), PlaceBlock("slider")),
        ("place_in_drawer", 7, _place_in_drawer(), PlaceBlock("drawer")),
        ("stack_block", 10, _stack(), StackBlock()),
        ("unstack_block", 11, _unstack(), UnstackBlock()),
        ("turn_on_lightbulb", 8, _toggle("lightbulb", 0, 1), SwitchLight("lightbulb", on=1)),
        ("turn_off_lightbulb", 8, _toggle("lightbulb", 1, 0), SwitchLight("lightbulb", on=0)),
        ("turn_on_led", 8, _toggle("led", 0, 1), SwitchLight("led", on=1)),
        ("turn_off_led", 8, _toggle("led", 1, 0), SwitchLight("led", on=0)),
        ("push_into_drawer", 9, _push_into_drawer(), PushIntoDrawer()),
    ]

    train = _read_sentences("instructions_train.json")
    evaluation = _read_sentences("instructions_eval.json")
    names = [name for name, *_ in specs]
    for sentences in (train, evaluation):
        if sorted(sentences) != sorted(names):  # a broken data file must not load silently
            raise RuntimeError(f"bundled instructions do not list exactly the {len(names)} tasks")
    return tuple(
        Task(
            name=name,
            category=category,
            rules=rules,
            instructions_train=tuple(train[name]),
            instruction_eval=evaluation[name][0],
            success_test=test,
        )
        for name, category, rules, test in specs
    )


TASKS: tuple[Task, ...] = _build_tasks()
TASKS_BY_NAME: dict[str, Task] = {task.name: task for task in TASKS}
TASK_NAMES: tuple[str, ...] = tuple(TASKS_BY_NAME)


def get_task(name: str) -> Task:
    """The task called ``name``; ValueError with the closest names if there is none."""
    return lookup_task(TASKS_BY_NAME, name, "CALVIN")


def applicable(task_name: str, state: Mapping[str, Value]) -> bool:
    """Whether the task can run from ``state`` with one definite outcome.

    As in CALVIN's chain sampling, a task that could act in several ways (``stack_block``
    with two free blocks on the table) does not count as applicable.
    """
    return len(get_task(task_name).next_states(state)) == 1


def apply(task_name: str, state: Mapping[str, Value]) -> SymbolicState:
    """The symbolic state after the task ran from ``state``; ValueError if not applicable."""
    outcomes = get_task(task_name).next_states(state)
    if len(outcomes) != 1:
        reason = "no rule applies" if not outcomes else f"{len(outcomes)} rules apply"
        raise ValueError(f"{task_name} is not applicable to {dict(state)}: {reason}")
    return outcomes[0]
