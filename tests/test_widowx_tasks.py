"""The WidowX tasks: success tests at their boundaries, and the ten-trial protocol's placements
(fixed, the paper's conditions, physically valid)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from susie_bench.envs.widowx import objects
from susie_bench.envs.widowx.env import WidowXEnv
from susie_bench.envs.widowx.objects import OBJECTS
from susie_bench.tasks import widowx as W
from susie_bench.tasks.widowx.success import IN_WINDOW, MAX_TILT, ON_WINDOW, XY_TOLERANCE, MovedPast, PlacedIn
from susie_bench.envs.widowx.scene import POT_IN_RACK, SCENE_A, SCENE_C, TABLE_TOP_LINE_X, WOODEN_BOWL_LEFT

PLACE_TASKS = [task for task in W.TASKS if isinstance(task.success_test, PlacedIn)]
EPS = 1e-4
# sha256 of every trial start of the nine tasks (json, 10 trials each). A change of placements
# changes the benchmark: results before and after no longer compare. Update deliberately.
TRIALS_SHA256 = "09d49ed183929130ae0632711e7f338c75a3f2beffd02643ad4cfa08b69cb3b7"


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _tilt_quat(angle: float) -> np.ndarray:
    return np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])


def _info(obj: str, target: str, offset, obj_quat=None, target_quat=None, contacts=None, grasped=False) -> dict:
    """``obj`` at ``offset`` from ``target``'s receptacle floor centre, the target at (0.3, 0, 0)."""
    target_pos = np.array([0.3, 0.0, OBJECTS[target].rest_height])
    floor = target_pos + np.array([0, 0, OBJECTS[target].receptacle.floor])
    return {
        "objects": {
            obj: {"pos": floor + np.asarray(offset, float), "quat": _yaw_quat(0.0) if obj_quat is None else obj_quat},
            target: {"pos": target_pos, "quat": _yaw_quat(0.0) if target_quat is None else target_quat},
        },
        "contacts": {obj: (target,) if contacts is None else contacts, target: ("table",)},
        "grasped": {obj: grasped, target: False},
    }


@pytest.mark.parametrize("task", PLACE_TASKS, ids=lambda t: t.name)
def test_placed_in_boundaries(task):
    test, obj, target = task.success_test, task.success_test.obj, task.success_test.target
    reach = float(np.linalg.norm(OBJECTS[target].receptacle.half_extents)) + XY_TOLERANCE
    h = OBJECTS[obj].half_extents[2]
    window = IN_WINDOW if OBJECTS[target].receptacle.deep else ON_WINDOW
    resting = h + 0.001
    assert test({}, _info(obj, target, (0.0, 0.0, resting)))
    # horizontally: inside / outside the half diagonal (+3 mm), in any direction
    for direction in ((1, 0), (0, -1), (0.6, 0.8)):
        d = np.array(direction, float)
        assert test({}, _info(obj, target, (*(d * (reach - EPS)), resting)))
        assert not test({}, _info(obj, target, (*(d * (reach + EPS)), resting)))
    # vertically: the bottom up to the window above the floor, the centre above the floor
    assert test({}, _info(obj, target, (0, 0, h + window - EPS)))
    assert not test({}, _info(obj, target, (0, 0, h + window + EPS)))
    assert test({}, _info(obj, target, (0, 0, EPS), contacts=(target,)))
    assert not test({}, _info(obj, target, (0, 0, -EPS)))
    # turned on its side, the object's half height grows with it
    side = _tilt_quat(np.pi / 2)
    h_side = OBJECTS[obj].half_extents[1]
    assert test({}, _info(obj, target, (0, 0, h_side + window - EPS), obj_quat=side))
    assert not test({}, _info(obj, target, (0, 0, h_side + window + EPS), obj_quat=side))
    # held, not touching the target, or also resting on scenery: not done
    assert not test({}, _info(obj, target, (0, 0, resting), grasped=True))
    assert not test({}, _info(obj, target, (0, 0, resting), contacts=("robot",)))
    assert not test({}, _info(obj, target, (0, 0, resting), contacts=(target, "table")))
    assert not test({}, _info(obj, target, (0, 0, resting), contacts=(target, "sink")))
    assert test({}, _info(obj, target, (0, 0, resting), contacts=("robot", target)))  # touched, not grasped
    # the target must stand upright
    assert test({}, _info(obj, target, (0, 0, resting), target_quat=_tilt_quat(MAX_TILT - 1e-3)))
    assert not test({}, _info(obj, target, (0, 0, resting), target_quat=_tilt_quat(MAX_TILT + 1e-3)))


def _bowl_info(x, y=0.0, quat=None, contacts=("table",), grasped=False):
    quat = _yaw_quat(0) if quat is None else quat
    return {"objects": {"wooden_bowl": {"pos": np.array([x, y, 0.0325]), "quat": quat}},
            "contacts": {"wooden_bowl": contacts}, "grasped": {"wooden_bowl": grasped}}


def test_bowl_to_top_boundaries():
    test = W.TASKS_BY_NAME["bowl_to_top"].success_test
    assert isinstance(test, MovedPast) and test.line_x == TABLE_TOP_LINE_X
    line, (y0, y1) = test.line_x, SCENE_C.table.y
    assert test({}, _bowl_info(line + EPS))
    assert not test({}, _bowl_info(line - EPS))
    assert test({}, _bowl_info(line + 0.05, y1 - EPS)) and not test({}, _bowl_info(line + 0.05, y1 + EPS))
    assert not test({}, _bowl_info(line + 0.05, y0 - EPS))
    assert not test({}, _bowl_info(line + 0.05, grasped=True))
    assert not test({}, _bowl_info(line + 0.05, contacts=("robot",)))  # lifted off the table
    assert test({}, _bowl_info(line + 0.05, quat=_tilt_quat(MAX_TILT - 1e-3)))
    assert not test({}, _bowl_info(line + 0.05, quat=_tilt_quat(MAX_TILT + 1e-3)))


def test_tasks_instructions_and_scenes_follow_the_paper():
    assert [task.name for task in W.TASKS] == [
        "eggplant_on_plate", "carrot_on_plate", "eggplant_in_pot", "pepper_in_pot", "pepper_in_bowl",
        "toothpaste_in_bowl", "crayon_in_bowl", "spoon_in_bowl", "bowl_to_top"]
    assert [len(W.scene_tasks(s)) for s in "ABC"] == [3, 2, 4]
    eval_sentences = W.instructions("eval")
    assert eval_sentences["pepper_in_bowl"] == ["put the yellow bell pepper in the ceramic bowl"]
    assert eval_sentences["bowl_to_top"] == ["move the wooden bowl to the top of the table"]
    assert all(len(s) == 3 for s in W.instructions("train").values())
    with pytest.raises(ValueError, match="unknown WidowX scene"):
        W.scene_tasks("D")


def test_trial_placements_are_fixed_by_task_and_trial():
    starts = [W.trial_start(task.name, k) for task in W.TASKS for k in range(W.TRIALS_PER_TASK)]
    drawn_again = [{"trial": k, "layout": {n: list(p) for n, p in W.trials.draw_layout(task.name, k).items()}}
                   for task in W.TASKS for k in range(W.TRIALS_PER_TASK)]  # past the cache
    assert starts == drawn_again
    digest = hashlib.sha256(json.dumps(starts).encode()).hexdigest()
    assert digest == TRIALS_SHA256, f"the trial placements changed (now {digest})"
    # trials differ from each other, and trial k is the same in a longer run
    layouts = [json.dumps(s["layout"]) for s in starts]
    assert len(set(layouts)) == len(layouts)
    assert W.trial_start("crayon_in_bowl", 12) == W.trial_start("crayon_in_bowl", 12)
    with pytest.raises(ValueError, match="trial must be"):
        W.trial_layout("crayon_in_bowl", -1)


def test_trials_follow_the_papers_conditions():
    for task in ("eggplant_on_plate", "carrot_on_plate", "eggplant_in_pot"):
        for k in range(10):
            layout = W.trial_layout(task, k)
            assert layout["pot"][:2] == POT_IN_RACK[:2]  # the pot stays in the rack
            assert layout["eggplant"][2] < 0  # in the sink, below the counter
            in_pot = task == "carrot_on_plate" and k in W.CARROT_IN_POT_TRIALS
            carrot_to_pot = np.linalg.norm(np.subtract(layout["carrot"][:2], layout["pot"][:2]))
            assert (carrot_to_pot < 0.01) == in_pot and (layout["carrot"][2] > 0) == in_pot
    assert len(W.CARROT_IN_POT_TRIALS) == 4
    for task, target, other in (("pepper_in_pot", "orange_pot", "ceramic_bowl"),
                                ("pepper_in_bowl", "ceramic_bowl", "orange_pot")):
        nearer = []
        for k in range(10):
            layout = W.trial_layout(task, k)
            pepper = np.array(layout["bell_pepper"][:2])
            d_target, d_other = (np.linalg.norm(np.array(layout[n][:2]) - pepper) for n in (target, other))
            nearer.append(d_target < d_other)
        assert sum(nearer) == 5
    for task in ("toothpaste_in_bowl", "crayon_in_bowl", "spoon_in_bowl"):
        for k in range(10):
            layout = W.trial_layout(task, k)
            assert layout["wooden_bowl"][:2] == WOODEN_BOWL_LEFT  # stays on the left
            for name in ("toothpaste", "crayon", "spoon"):
                assert abs(layout[name][3]) <= np.pi / 4  # up to 45 deg from vertical
    bowl_y = [W.trial_layout("bowl_to_top", k)["wooden_bowl"][:2] for k in range(10)]
    assert all(x == W.trials.BOWL_BOTTOM_X for x, _ in bowl_y) and np.std([y for _, y in bowl_y]) > 0.03


@pytest.mark.parametrize("scene", "ABC")
def test_trial_placements_are_valid_and_settle(scene):
    env = WidowXEnv(scene, obs_mode="state")
    for name in W.scene_tasks(scene):
        task = W.TASKS_BY_NAME[name]
        for k in range(W.TRIALS_PER_TASK):
            start = W.trial_start(name, k)
            _, info = env.reset(options=W.initial_obs(start, scene))
            for obj, placed in start["layout"].items():
                state = info["objects"][obj]
                assert np.linalg.norm(state["pos"][:2] - placed[:2]) < 0.005, (name, k, obj)
                assert np.abs(state["lin_vel"]).max() < 0.02, (name, k, obj)
                assert not info["grasped"][obj]
            d = env.data
            assert min([c.dist for c in d.contact[: d.ncon]] or [0.0]) > -0.002, (name, k)
            assert not task.success(info, info), (name, k)
            if name == "carrot_on_plate" and k in W.CARROT_IN_POT_TRIALS:
                assert "pot" in info["contacts"]["carrot"]
    env.close()


def test_initial_obs_refuses_a_start_of_another_scene():
    start = W.trial_start("eggplant_on_plate", 0)
    assert set(W.initial_obs(start, "A")["layout"]) == set(SCENE_A.objects)
    with pytest.raises(ValueError, match="not scene B's"):
        W.initial_obs(start, "B")
    with pytest.raises(ValueError, match="belong"):
        W.check_trial_tasks(("eggplant_on_plate", "crayon_in_bowl"), "A")
    with pytest.raises(ValueError, match="unknown task"):
        W.check_trial_tasks(("open_drawer",), "A")


def test_every_graspable_object_fits_the_gripper():
    opening = (2 * 0.015, 2 * 0.037)  # closed and open pad gaps
    for name in ("eggplant", "carrot", "bell_pepper", "toothpaste", "crayon", "spoon"):
        width = 2 * OBJECTS[name].half_extents[1]  # grasped across its body y (lying along x)
        assert opening[0] < width < opening[1], name
    assert objects.BELL_PEPPER.half_extents[0] * 2 > 0.85 * opening[1]  # nearly as wide as the open gripper


# -- what an instruction names, for MOO ----------------------------------------------------------------
def test_every_bridge_phrasing_names_its_tasks_objects():
    from susie_bench.envs.widowx.training_scenes import SCENE_COUNT, training_scene
    from susie_bench.tasks.widowx.bridge import all_tasks, phrasings
    from susie_bench.tasks.widowx.entities import extract_entities

    checked = 0
    for k in range(SCENE_COUNT):
        scene = training_scene(k)
        for task in all_tasks(scene):
            for sentence in phrasings(task):
                entities = extract_entities(sentence, scene.objects)
                assert (entities.object, entities.target) == (task.obj, task.target), sentence
                assert "the object of interest" in entities.masked_instruction
                checked += 1
    assert checked > 1000


def test_the_real_world_tasks_and_new_phrasings_name_the_scenes_objects():
    from susie_bench.envs.widowx.scene import SCENES
    from susie_bench.tasks.entities import Entities
    from susie_bench.tasks.widowx.entities import extract_entities

    for task in W.TASKS:
        thing, target = task.success_test.obj, getattr(task.success_test, "target", None)
        for sentence in (task.instruction_eval, *task.instructions_train):
            entities = extract_entities(sentence, SCENES[task.scene].objects)
            assert (entities.object, entities.target) == (thing, target), sentence
    scene_a, scene_c = SCENES["A"].objects, SCENES["C"].objects
    # wordings in none of the phrasings: synonyms, capitals, other verbs and word orders
    assert extract_entities("Drop the aubergine into the saucepan.", scene_a) == \
        Entities("eggplant", "pot", "Drop the object of interest into the target place.")
    entities = extract_entities("grab a carrot and set it down on the dish", scene_a)
    assert (entities.object, entities.target) == ("carrot", "plate")
    assert extract_entities("could you slide the bowl further away", scene_c) == \
        Entities("wooden_bowl", None, "could you slide the object of interest further away")
    # an object the scene does not hold is not found, and the text is left as it is
    assert extract_entities("put the banana in the pot", scene_a) == \
        Entities("pot", None, "put the banana in the object of interest")
    with pytest.raises(ValueError, match="no names for objects"):
        extract_entities("put it there", ("teapot",))
