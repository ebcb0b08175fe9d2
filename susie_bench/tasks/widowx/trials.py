"""The real-world protocol's trials: 10 per task, each a fixed placement of the scene's objects.

The paper varies the objects' positions and orientations between trials and uses the same
placements for every method. Here trial ``k`` of a task is drawn by a generator seeded with
(``TRIAL_SEED``, the task's name, ``k``) alone, so it is the same for every agent, every run
and every machine, and a run with more trials than ten only adds new ones. The placements
follow the paper's appendix:

* Scene A: the pot always stands in the drying rack; the plate, the eggplant and the carrot
  lie in the sink, placed anew every trial. For "put the carrot on the plate" the carrot
  starts in the pot in 4 of the 10 trials (:data:`CARROT_IN_POT_TRIALS`), otherwise in the
  sink; the eggplant always starts in the sink.
* Scene B: the bell pepper, the orange pot and the ceramic bowl are placed anew every trial;
  in even trials the target container is the nearer one to the pepper, in odd trials the
  farther (by at least :data:`NEARER_MARGIN` between the centre distances), so 5 and 5.
  The distractors lie round the edges.
* Scene C: for "put X in the wooden bowl" the bowl stays on the left and the toothpaste,
  the crayon and the spoon are placed anew, each turned up to 45 deg from pointing away from
  the robot (vertical in the camera image). For "move the wooden bowl to the top of the
  table" the bowl starts at the bottom (:data:`BOWL_BOTTOM_X`), its left-right position varying,
  and the other objects lie clear of its way up.

Every object rests on its support 2 mm up (``placement.resting``), footprints at least 1 cm
apart and wholly in the camera's view; the env lets them settle.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Mapping
from typing import Any

import numpy as np

from susie_bench.envs.widowx import placement
from susie_bench.envs.widowx.objects import OBJECTS
from susie_bench.envs.widowx.placement import Layout
from susie_bench.envs.widowx.scene import SCENE_A, SCENE_B, SCENE_C, SCENES, Region
from susie_bench.tasks.widowx.tasks import TASKS_BY_NAME, get_task, scene_tasks

TRIALS_PER_TASK = 10
TRIAL_STEPS = 120  # 24 s at 5 Hz per trial (SimplerEnv allows 60 steps for its put-on tasks, 120 in the sink)
TRIAL_SEED = 2310  # any fixed number; changing it changes every trial
CARROT_IN_POT_TRIALS = (1, 3, 6, 8)
NEARER_MARGIN = 0.05  # m between the two containers' distances to the pepper
BOWL_BOTTOM_X = 0.23
BOWL_BOTTOM_Y = (-0.14, 0.14)
CARROT_IN_POT_JITTER = 0.006  # m, the carrot's centre about the pot's
_ATTEMPTS = 500


def task_key(task: str) -> int:
    """A task's number in the trial seeds: from its name (``hash()`` differs between processes)."""
    return int.from_bytes(hashlib.sha256(task.encode("utf-8")).digest()[:4], "little")


def trial_rng(task: str, trial: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([TRIAL_SEED, task_key(task), trial]))


def _place_all(rng, scene, names, regions: Mapping[str, Region], placed: Layout, keep_out=()) -> Layout | None:
    """Each of ``names`` in its region and the camera's view, clear of ``placed`` and of the
    ``keep_out`` footprints."""
    placed = dict(placed)
    for name in names:
        for _ in range(_ATTEMPTS):
            spot = placement.sample_in_region(rng, scene, name, regions[name], placed, tries=1)
            if spot is not None and all(
                    placement.footprints_apart(placement.footprint(name, spot[0], spot[1], spot[3]), area,
                                               placement.MIN_GAP) for area in keep_out):
                placed[name] = spot
                break
        else:
            return None
    return placed


def _scene_a(task: str, trial: int, rng: np.random.Generator) -> Layout | None:
    spawn = SCENE_A.spawn
    pot = placement.spot_placement("pot", spawn["pot"])
    layout: Layout = {"pot": pot}
    in_sink = ["plate", "eggplant", "carrot"]
    if task == "carrot_on_plate" and trial in CARROT_IN_POT_TRIALS:
        in_sink.remove("carrot")
        floor_z = pot[2] + OBJECTS["pot"].receptacle.floor
        dx, dy = rng.uniform(-CARROT_IN_POT_JITTER, CARROT_IN_POT_JITTER, 2)
        layout["carrot"] = placement.resting("carrot", pot[0] + dx, pot[1] + dy, rng.uniform(-np.pi, np.pi), floor_z)
    layout = _place_all(rng, SCENE_A, in_sink, spawn, layout)
    return None if layout is None else {name: layout[name] for name in SCENE_A.objects}


def _scene_b(task: str, trial: int, rng: np.random.Generator) -> Layout | None:
    target, other = ("orange_pot", "ceramic_bowl") if task == "pepper_in_pot" else ("ceramic_bowl", "orange_pot")
    nearer = trial % 2 == 0
    spawn = SCENE_B.spawn
    for _ in range(_ATTEMPTS):
        layout = _place_all(rng, SCENE_B, ("bell_pepper", "orange_pot", "ceramic_bowl"), spawn, {})
        if layout is None:
            continue
        pepper = np.array(layout["bell_pepper"][:2])
        to_target, to_other = (np.linalg.norm(np.array(layout[name][:2]) - pepper) for name in (target, other))
        if (to_other - to_target if nearer else to_target - to_other) >= NEARER_MARGIN:
            layout = _place_all(rng, SCENE_B, ("sponge", "cup", "banana"), spawn, layout)
            if layout is not None:
                return {name: layout[name] for name in SCENE_B.objects}
    return None


def _scene_c(task: str, trial: int, rng: np.random.Generator) -> Layout | None:
    spawn = SCENE_C.spawn
    small = ("toothpaste", "crayon", "spoon")
    if task != "bowl_to_top":
        bowl = placement.spot_placement("wooden_bowl", spawn["wooden_bowl"])
        layout = _place_all(rng, SCENE_C, small, spawn, {"wooden_bowl": bowl})
        return None if layout is None else {name: layout[name] for name in SCENE_C.objects}
    bowl = placement.resting("wooden_bowl", BOWL_BOTTOM_X, rng.uniform(*BOWL_BOTTOM_Y), 0.0, 0.0)
    # the bowl's way to the top: a strip as wide as the bowl plus 2 cm each side, up to the far edge
    r = OBJECTS["wooden_bowl"].half_extents[0] + 0.02
    way = np.array([[BOWL_BOTTOM_X - r, bowl[1] - r], [SCENE_C.table.x[1], bowl[1] - r],
                    [SCENE_C.table.x[1], bowl[1] + r], [BOWL_BOTTOM_X - r, bowl[1] + r]])
    anywhere = Region(x=(0.12, 0.5), y=(-0.3, 0.3), z=0.0, yaw=(-np.pi / 4, np.pi / 4))
    layout = _place_all(rng, SCENE_C, small, {name: anywhere for name in small}, {"wooden_bowl": bowl}, keep_out=(way,))
    return None if layout is None else {name: layout[name] for name in SCENE_C.objects}


_SCENE_TRIALS = {"A": _scene_a, "B": _scene_b, "C": _scene_c}


def trial_layout(task: str, trial: int) -> Layout:
    """The placement of every object of the task's scene in trial ``trial`` (0, 1, ...)."""
    get_task(task)
    if not isinstance(trial, (int, np.integer)) or isinstance(trial, bool) or trial < 0:
        raise ValueError(f"trial must be an integer >= 0, got {trial!r}")
    return dict(_cached_layout(task, int(trial)))


def draw_layout(task: str, trial: int) -> Layout:
    """Draw trial ``trial`` of ``task`` from its generator (what :func:`trial_layout` caches)."""
    rng = trial_rng(task, trial)
    for _ in range(20):
        layout = _SCENE_TRIALS[TASKS_BY_NAME[task].scene](task, trial, rng)
        if layout is not None:
            return layout
    raise RuntimeError(f"could not lay out trial {trial} of {task!r}")  # the regions leave ample room


@functools.lru_cache(maxsize=None)
def _cached_layout(task: str, trial: int) -> tuple[tuple[str, placement.Placement], ...]:
    # Drawing the crowded sink takes tens of milliseconds of rejection sampling; a run asks once
    # per episode, the protocol's tests and tools many times.
    return tuple(draw_layout(task, trial).items())


def trial_start(task: str, trial: int) -> dict[str, Any]:
    """Trial ``trial`` of ``task`` as the protocol records it (JSON-able): the trial number and
    every object's ``[x, y, z, yaw]``."""
    return {"trial": int(trial), "layout": {name: list(p) for name, p in trial_layout(task, trial).items()}}


def initial_obs(start_state: Mapping[str, Any], scene: str, rng: np.random.Generator | None = None) -> dict[str, Any]:
    """The ``env.reset`` options of a trial start (``rng`` is unused: the placement is fixed)."""
    if scene not in SCENES:
        raise ValueError(f"unknown WidowX scene {scene!r}; expected one of {sorted(SCENES)}")
    layout = start_state.get("layout") if isinstance(start_state, Mapping) else None
    if not isinstance(layout, Mapping):
        raise ValueError("a WidowX start state is {'trial': k, 'layout': {object: [x, y, z, yaw]}}, "
                         f"got {start_state!r}")
    expected = set(SCENES[scene].objects)
    if set(layout) != expected:
        raise ValueError(f"the start's objects {sorted(layout)} are not scene {scene}'s {sorted(expected)}")
    return {"layout": {name: tuple(value) for name, value in layout.items()}}


def check_trial_tasks(tasks, scene: str) -> None:
    """ValueError naming the problem if a task is unknown or not one of ``scene``'s."""
    valid = scene_tasks(scene)
    unknown = [task for task in tasks if task not in TASKS_BY_NAME]
    elsewhere = [task for task in tasks if task in TASKS_BY_NAME and task not in valid]
    if unknown or elsewhere:
        problems = ([f"unknown task(s) {', '.join(map(repr, unknown))}"] if unknown else []) + (
            [f"{', '.join(map(repr, elsewhere))} belong(s) to another scene"] if elsewhere else [])
        raise ValueError(f"{'; '.join(problems)}. Scene {scene}'s tasks: {', '.join(valid)}")
