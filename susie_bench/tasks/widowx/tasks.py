"""The SuSIE paper's nine real-world tasks: scene, success test and instructions of each."""

from __future__ import annotations

import os
from dataclasses import dataclass

from susie_bench.envs.widowx.scene import SCENE_C, TABLE_TOP_LINE_X
from susie_bench.tasks.instructions import instruction_sets, lookup_task
from susie_bench.tasks.widowx.success import Info, MovedPast, PlacedIn

SuccessTest = PlacedIn | MovedPast


@dataclass(frozen=True)
class Task:
    """One real-world task.

    ``label`` is the paper's row name in its Tables 2-4; ``instruction_eval`` the sentence the
    evaluation gives the agent (the paper's phrasing); ``instructions_train`` paraphrases.
    """

    name: str
    scene: str
    label: str
    instruction_eval: str
    instructions_train: tuple[str, ...]
    success_test: SuccessTest

    @property
    def category(self) -> str:
        """The scene, as ``susie-bench tasks`` lists it in its first column."""
        return self.scene

    def success(self, start_info: Info, info: Info) -> bool:
        return self.success_test(start_info, info)


TASKS: tuple[Task, ...] = (
    Task("eggplant_on_plate", "A", "Eggplant on plate", "put the eggplant on the plate",
         ("place the eggplant on the plate", "move the eggplant onto the plate",
          "put the purple eggplant on the pink plate"),
         PlacedIn("eggplant", "plate")),
    Task("carrot_on_plate", "A", "Carrot on plate", "put the carrot on the plate",
         ("place the carrot on the plate", "move the carrot onto the plate", "put the orange carrot on the pink plate"),
         PlacedIn("carrot", "plate")),
    Task("eggplant_in_pot", "A", "Eggplant in pot", "put the eggplant in the pot",
         ("place the eggplant in the pot", "put the eggplant into the silver pot", "move the eggplant into the pot"),
         PlacedIn("eggplant", "pot")),
    Task("pepper_in_pot", "B", "Bell pepper in pot", "put the yellow bell pepper in the orange pot",
         ("put the bell pepper in the pot", "place the yellow pepper into the orange pot",
          "move the bell pepper into the orange pot"),
         PlacedIn("bell_pepper", "orange_pot")),
    Task("pepper_in_bowl", "B", "Bell pepper in bowl", "put the yellow bell pepper in the ceramic bowl",
         ("put the bell pepper in the bowl", "place the yellow pepper into the white ceramic bowl",
          "move the bell pepper into the ceramic bowl"),
         PlacedIn("bell_pepper", "ceramic_bowl")),
    Task("toothpaste_in_bowl", "C", "Toothpaste in bowl", "put the toothpaste in the wooden bowl",
         ("place the toothpaste in the wooden bowl", "put the tube of toothpaste into the wooden bowl",
          "move the toothpaste into the bowl"),
         PlacedIn("toothpaste", "wooden_bowl")),
    Task("crayon_in_bowl", "C", "Crayon in bowl", "put the crayon in the wooden bowl",
         ("place the crayon in the wooden bowl", "put the orange crayon into the wooden bowl",
          "move the crayon into the bowl"),
         PlacedIn("crayon", "wooden_bowl")),
    Task("spoon_in_bowl", "C", "Spoon in bowl", "put the spoon in the wooden bowl",
         ("place the spoon in the wooden bowl", "put the metal spoon into the wooden bowl",
          "move the spoon into the bowl"),
         PlacedIn("spoon", "wooden_bowl")),
    Task("bowl_to_top", "C", "Bowl to top", "move the wooden bowl to the top of the table",
         ("push the wooden bowl to the top of the table", "move the bowl to the far side of the table",
          "slide the wooden bowl to the top of the table"),
         MovedPast("wooden_bowl", TABLE_TOP_LINE_X, SCENE_C.table.y)),
)
TASKS_BY_NAME: dict[str, Task] = {task.name: task for task in TASKS}
TASK_NAMES = tuple(TASKS_BY_NAME)
SCENE_NAMES = ("A", "B", "C")


def scene_tasks(scene: str) -> tuple[str, ...]:
    """The tasks of ``scene`` ("A", "B" or "C"), in the paper's order."""
    if scene not in SCENE_NAMES:
        raise ValueError(f"unknown WidowX scene {scene!r}; expected one of {SCENE_NAMES}")
    return tuple(task.name for task in TASKS if task.scene == scene)


def get_task(name: str) -> Task:
    """The task called ``name``; ValueError with the closest names if there is none."""
    return lookup_task(TASKS_BY_NAME, name, "WidowX")


def instructions(which: str | os.PathLike = "eval") -> dict[str, list[str]]:
    """Sentences per task name: ``"eval"`` (the paper's phrasing), ``"train"`` (three
    paraphrases each), or the path of a JSON file ``{task_name: [sentence, ...]}``."""
    return instruction_sets(TASKS, which)
