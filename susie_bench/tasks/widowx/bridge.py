"""The tasks of the bridge-like training scenes, and their instructions in BridgeData's style.

Three task families, each with its success test (:mod:`susie_bench.tasks.widowx.success`) and
several phrasings:

* ``put_on``: put a thing on the plate (:class:`PlacedIn`, the plate's 2 cm window);
* ``put_in``: put a thing in a pot, a bowl or the frying pan (:class:`PlacedIn`);
* ``move``: push a pot, a bowl, the pan, the plate, the block or the tin 8 cm or more to the
  left, the right, forward or back (:class:`MovedBy`), on a flat table or counter.

:func:`feasible_tasks` lists what can be asked in a scene's current state (the thing is not
already there; a push has room, stays on the surface and in the camera's view),
:func:`sample_task` draws one of them and one of its phrasings. Phrasings follow BridgeData
V2's crowd-sourced labels: lower case, imperative, with or without articles ("put eggplant
into pot", "place the carrot on the plate", "move the pot to the left side of the table").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from susie_bench.envs.widowx import placement
from susie_bench.envs.widowx.objects import OBJECTS
from susie_bench.envs.widowx.scene import SceneLayout
from susie_bench.envs.widowx.objects import rotation
from susie_bench.tasks.widowx.success import DIRECTIONS, MovedBy, PlacedIn

FAMILIES = ("put_on", "put_in", "move")
PUSHABLE = ("plate", "pot", "orange_pot", "plastic_bowl", "pan", "block", "tin")
PUSH_DISTANCE = 0.08  # m a "move" task asks for
# What people call the objects: the first name is the plain one.
NAMES: dict[str, tuple[str, ...]] = {
    "eggplant": ("eggplant", "purple eggplant"),
    "carrot": ("carrot", "orange carrot"),
    "bell_pepper": ("yellow pepper", "bell pepper", "yellow bell pepper"),
    "spoon": ("spoon", "metal spoon"),
    "corn": ("corn", "ear of corn", "yellow corn"),
    "lemon": ("lemon", "yellow lemon"),
    "block": ("red block", "block", "red cube"),
    "tin": ("can", "tin can", "green can"),
    "plate": ("plate", "pink plate"),
    "pot": ("pot", "silver pot", "metal pot"),
    "orange_pot": ("orange pot", "pot"),
    "plastic_bowl": ("blue bowl", "bowl", "plastic bowl"),
    "pan": ("frying pan", "pan", "black pan"),
}
_PUT_ON = ("put the {o} on the {t}", "put {o} on {t}", "place the {o} on the {t}", "move the {o} onto the {t}",
           "pick up the {o} and put it on the {t}", "put the {o} on top of the {t}")
_PUT_IN = ("put the {o} in the {t}", "put {o} into {t}", "place the {o} inside the {t}",
           "pick up the {o} and drop it in the {t}", "move the {o} into the {t}", "put the {o} into the {t}")
_MOVE = {
    "left": ("move the {o} to the left", "push the {o} to the left", "slide the {o} left",
             "move the {o} to the left side of the table"),
    "right": ("move the {o} to the right", "push the {o} to the right", "slide the {o} right",
              "move the {o} to the right side of the table"),
    "forward": ("push the {o} forward", "move the {o} away from the robot", "slide the {o} to the top of the table",
                "push the {o} to the back of the table"),
    "back": ("pull the {o} toward the robot", "move the {o} closer to the robot", "slide the {o} back",
             "move the {o} to the front of the table"),
}
MIN_PINCH_REACH, MAX_PINCH_REACH = 0.15, 0.46  # m from the base where a push may start and end


@dataclass(frozen=True)
class TrainingTask:
    """One task of a training scene: its family, the thing, the container or direction."""

    family: str
    obj: str
    target: str | None = None
    direction: str | None = None

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"unknown task family {self.family!r}; expected one of {FAMILIES}")
        if self.obj not in NAMES:
            raise ValueError(f"no training task moves {self.obj!r}; the training objects are {sorted(NAMES)}")

    @property
    def name(self) -> str:
        return f"{self.family}:{self.obj}:{self.target or self.direction}"

    @property
    def success_test(self) -> PlacedIn | MovedBy:
        if self.family == "move":
            return MovedBy(self.obj, self.direction, PUSH_DISTANCE)
        return PlacedIn(self.obj, self.target)

    def success(self, start_info: Mapping[str, Any], info: Mapping[str, Any]) -> bool:
        return self.success_test(start_info, info)


def phrasings(task: TrainingTask) -> list[str]:
    """Every sentence that asks for ``task`` (the templates times the objects' names)."""
    if task.family == "move":
        templates = _MOVE[task.direction]
        return [t.format(o=o) for t in templates for o in NAMES[task.obj]]
    templates = _PUT_ON if task.family == "put_on" else _PUT_IN
    return [t.format(o=o, t=name) for t in templates for o in NAMES[task.obj] for name in NAMES[task.target]]


def _rests_on(info: Mapping[str, Any], name: str, target: str) -> bool:
    return PlacedIn(name, target)(info, info)


def _push_room(scene: SceneLayout, info: Mapping[str, Any], name: str, direction: str) -> bool:
    """Whether ``name`` can be pushed PUSH_DISTANCE + 3 cm toward ``direction`` on the flat
    surface: the hand behind it and the object at the end within reach, the object in view at
    the end and its sweep clear of the other objects."""
    pos = np.asarray(info["objects"][name]["pos"], float)
    quat = info["objects"][name]["quat"]
    unit = np.array(DIRECTIONS[direction])
    half = float(np.max(np.asarray(OBJECTS[name].half_extents[:2])))
    travel = PUSH_DISTANCE + 0.03
    start_hand = pos[:2] - unit * (half + 0.03)
    end_hand = start_hand + unit * travel
    end = pos[:2] + unit * travel
    for xy in (start_hand, end_hand):
        if not MIN_PINCH_REACH <= float(np.hypot(*xy)) <= MAX_PINCH_REACH:
            return False
    if not placement.in_view(scene, name, (end[0], end[1], pos[2], _yaw(quat))):
        return False
    table = getattr(scene, "table", None)
    if table is None or not (table.x[0] + half < end[0] < table.x[1] - half and table.y[0] + half < end[1] < table.y[1] - half):
        return False
    # the sweep: from behind the hand to past the object's end position, as wide as the object
    side = np.array([-unit[1], unit[0]])
    a, b = start_hand - unit * 0.02, end + unit * half
    sweep = np.array([a - side * (half + 0.01), b - side * (half + 0.01), b + side * (half + 0.01),
                      a + side * (half + 0.01)])
    for other in scene.objects:
        if other == name:
            continue
        opos = np.asarray(info["objects"][other]["pos"], float)
        corners = placement.footprint(other, opos[0], opos[1], _yaw(info["objects"][other]["quat"]))
        if not placement.footprints_apart(sweep, corners, 0.005):
            return False
    if scene.stove is not None:  # nothing is pushed onto, off or across the stove
        (x0, x1), (y0, y1) = scene.stove.x, scene.stove.y
        stove = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        if not placement.footprints_apart(sweep, stove, 0.01):
            return False
    return True


def _yaw(quat) -> float:
    mat = rotation(quat)
    return float(np.arctan2(mat[1, 0], mat[0, 0]))


def fits_in(obj: str, target: str) -> bool:
    """Whether ``obj`` is short enough to lie in (or on) ``target``: at most 4 cm longer than
    the receptacle is wide (a longer thing would stick out over the rim, as the spoon does
    from a pot)."""
    return 2 * max(OBJECTS[obj].half_extents[:2]) <= 2 * OBJECTS[target].receptacle.half_extents[0] + 0.04


def all_tasks(scene: SceneLayout) -> list[TrainingTask]:
    """Every task of the families that ``scene``'s objects allow, feasible now or not."""
    things = [name for name in scene.objects if name in NAMES and OBJECTS[name].receptacle is None]
    tasks = [TrainingTask("put_in" if OBJECTS[target].receptacle.deep else "put_on", obj, target)
             for obj in things for target in scene.objects
             if target in NAMES and OBJECTS[target].receptacle is not None and fits_in(obj, target)]
    tasks += [TrainingTask("move", obj, direction=direction) for obj in scene.objects if obj in PUSHABLE
              for direction in DIRECTIONS]
    return tasks


def feasible_tasks(scene: SceneLayout, info: Mapping[str, Any]) -> list[TrainingTask]:
    """The tasks that can be asked in ``scene`` in the state ``info`` describes, in a fixed order."""
    present = set(scene.objects)
    things = [name for name in scene.objects if name in NAMES and OBJECTS[name].receptacle is None]
    tasks: list[TrainingTask] = []
    for obj in things:
        for target in scene.objects:
            receptacle = OBJECTS[target].receptacle
            if (target not in NAMES or receptacle is None or _rests_on(info, obj, target)
                    or not fits_in(obj, target)):
                continue
            tasks.append(TrainingTask("put_in" if receptacle.deep else "put_on", obj, target))
    if scene.sink is None:
        for obj in (name for name in PUSHABLE if name in present):
            if set(info["contacts"][obj]) - {"table"}:  # on the table and touching nothing else
                continue
            for direction in DIRECTIONS:
                if _push_room(scene, info, obj, direction):
                    tasks.append(TrainingTask("move", obj, direction=direction))
    return tasks


def sample_task(scene: SceneLayout, info: Mapping[str, Any], rng: np.random.Generator,
                families: Sequence[str] = FAMILIES) -> tuple[TrainingTask, str] | None:
    """A feasible task (its family uniform among the feasible families, then uniform within it)
    and one of its phrasings, or None if none is feasible."""
    tasks = [task for task in feasible_tasks(scene, info) if task.family in families]
    if not tasks:
        return None
    available = [family for family in families if any(task.family == family for task in tasks)]
    family = available[int(rng.integers(len(available)))]
    options = [task for task in tasks if task.family == family]
    task = options[int(rng.integers(len(options)))]
    sentences = phrasings(task)
    return task, sentences[int(rng.integers(len(sentences)))]
