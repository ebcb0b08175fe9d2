"""MOO's perception layer: the entities of every bundled instruction, ground-truth boxes from
segmentation, the perturbed detector's errors, the mask image, and the training-time boxes
cache over a dataset split."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))  # fake_expert lives beside the tests

from susie_bench.agents.detection import CONFUSABLE, GroundTruthDetector, PerturbedDetector, mask_image
from susie_bench.data import boxes as boxes_module, calvin_format
from susie_bench.data.boxes import EntityBoxes, build_boxes, env_state
from susie_bench.data.calvin_dataset import CalvinDataset
from susie_bench.collection.calvin import CollectConfig, collect_split
from susie_bench.envs.calvin import geometry as L
from susie_bench.envs.calvin.env import CalvinEnv
from susie_bench.envs.calvin.segmentation import ENTITY_NAMES, EntityLocator, project_to_static_image
from susie_bench.envs.rendering import SegmentationRenderer
from susie_bench.tasks.calvin import TASK_NAMES
from susie_bench.tasks.calvin.entities import extract_entities
from susie_bench.tasks.entities import Entities

from conftest import scene_obs

TASK_DIR = Path(__file__).resolve().parents[1] / "susie_bench" / "tasks" / "calvin"


# -- entities ---------------------------------------------------------------------------------------
def expected_entities(task: str) -> tuple[str | None, str | None]:
    """What each task's instructions must name, from the task's name alone."""
    colored = re.fullmatch(r"(?:rotate|push|lift)_(red|blue|pink)_block_\w+", task)
    if colored:
        return f"{colored.group(1)} block", None
    if task.startswith("move_slider_"):
        return "sliding door", None
    if task in ("open_drawer", "close_drawer"):
        return "drawer handle", None
    if task.endswith("_lightbulb"):
        return "switch", None
    if task.endswith("_led"):
        return "button", None
    return {
        "place_in_slider": ("block", "shelf"),
        "place_in_drawer": ("block", "drawer"),
        "push_into_drawer": ("block", "drawer"),
        "stack_block": ("block", "block"),
        "unstack_block": ("block", None),
    }[task]


def bundled_phrasings() -> dict[str, list[str]]:
    """Task -> its ten training phrasings and its evaluation phrasing."""
    phrasings: dict[str, list[str]] = {}
    for filename in ("instructions_train.json", "instructions_eval.json"):
        for task, sentences in json.loads((TASK_DIR / filename).read_text()).items():
            phrasings.setdefault(task, []).extend(sentences)
    return phrasings


PHRASINGS = bundled_phrasings()


def test_phrasings_cover_all_34_tasks():
    assert set(PHRASINGS) == set(TASK_NAMES) and len(TASK_NAMES) == 34
    assert all(len(sentences) == 11 for sentences in PHRASINGS.values())


@pytest.mark.parametrize("task", TASK_NAMES)
def test_entities_of_every_phrasing(task):
    for sentence in PHRASINGS[task]:
        entities = extract_entities(sentence)
        assert (entities.object, entities.target) == expected_entities(task), sentence
        assert {entities.object, entities.target} - {None} <= set(ENTITY_NAMES)
        masked = entities.masked_instruction
        assert masked.count("object of interest") == 1, masked
        assert masked.count("target place") == (1 if entities.target else 0), masked
        # Only the entity phrases changed: the rest of the words are the sentence's, in order.
        rest = masked.replace("the object of interest", " ").replace("the target place", " ").replace(" and ", " ")
        words = iter(re.findall(r"\w+", sentence))
        assert all(any(word == w for w in words) for word in re.findall(r"\w+", rest)), (sentence, masked)


@pytest.mark.parametrize("task", TASK_NAMES)
def test_masked_instruction_hides_the_entities(task):
    hidden = {"place_in_slider": r"shelf|cupboard|cabinet|slider", "place_in_drawer": r"drawer",
              "push_into_drawer": r"drawer", "open_drawer": r"drawer", "close_drawer": r"drawer",
              "stack_block": r"block|cube", "move_slider_left": r"door|slider|panel",
              "move_slider_right": r"door|slider|panel"}.get(task)
    for sentence in PHRASINGS[task]:
        masked = extract_entities(sentence).masked_instruction.lower()
        assert not re.search(r"\b(red|blue|pink)\b", masked), masked
        if hidden:
            assert not re.search(rf"\b({hidden})", masked), masked


@pytest.mark.parametrize("sentence, expected", [
    ("push the red block to the left", Entities("red block", None, "push the object of interest to the left")),
    ("place it in the open drawer", Entities("block", "drawer", "place the object of interest in the target place")),
    ("stack blocks", Entities("block", "block", "stack the object of interest and the target place")),
    ("take the top block off the stack", Entities("block", None, "take the object of interest off the stack")),
    ("flip the switch so the lamp lights up",
     Entities("switch", None, "flip the object of interest so the lamp lights up")),
    ("illuminate the green LED", Entities("button", None, "illuminate the object of interest")),
    ("wave at the camera", Entities(None, None, "wave at the camera")),
])
def test_entities_examples(sentence, expected):
    assert extract_entities(sentence) == expected


# -- ground-truth boxes ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def env_d():
    env = CalvinEnv("D", obs_mode="rgb")
    yield env
    env.close()


@pytest.fixture(scope="module")
def locator(env_d):
    locator = EntityLocator(env_d.model, size=200)
    yield locator
    locator.close()


def reset_to(env, **blocks):
    obs, _ = env.reset(options={"scene_obs": scene_obs(**blocks)})
    return obs


def contains(box, point) -> bool:
    x0, y0, x1, y1 = box
    return x0 <= point[0] <= x1 and y0 <= point[1] <= y1


@pytest.mark.parametrize("red", [(0.10, -0.10), (-0.15, -0.05), (0.30, -0.14)])
def test_block_box_contains_its_projected_centre(env_d, locator, red):
    obs = reset_to(env_d, red=red)
    centre = env_d.current_info()["blocks"]["red_block"]["pos"]
    box, _ = locator.boxes(env_d, "red block", None)
    assert box is not None and contains(box, project_to_static_image(env_d, centre))
    # ... and it is where the RGB image shows red.
    rgb = obs["rgb_static"].astype(int)
    rows, cols = np.nonzero((rgb[..., 0] > 150) & (rgb[..., 1] < 60) & (rgb[..., 2] < 60))
    assert contains(box, (cols.mean(), rows.mean()))


def test_boxes_at_another_image_size_scale(env_d, locator):
    reset_to(env_d)
    small_locator = EntityLocator(env_d.model, size=100)
    for name in ("red block", "drawer handle", "switch"):
        big, small = locator.boxes(env_d, name, None)[0], small_locator.boxes(env_d, name, None)[0]
        assert np.allclose(np.array(small), np.array(big) / 2, atol=1.5), name
    small_locator.close()


def test_hidden_and_out_of_view_entities_have_no_box(env_d, locator):
    state = scene_obs()
    in_drawer = [env_d.layout.drawer_x, -0.06, L.DRAWER_FLOOR_Z + 0.02]  # the drawer is closed
    behind_cabinet = [0.05, 0.48, 0.0205]  # on the floor behind the desk, right of the image
    state[12:15] = in_drawer
    state[18:21] = behind_cabinet
    env_d.reset(options={"scene_obs": state})
    assert 0 <= project_to_static_image(env_d, in_drawer)[0] < 200  # in view, but under the desk
    assert project_to_static_image(env_d, behind_cabinet)[0] > 200
    assert locator.boxes(env_d, "blue block", "pink block") == (None, None)
    assert locator.boxes(env_d, "red block", "drawer")[0] is not None


def test_every_entity_is_found_in_a_plain_scene(env_d, locator):
    reset_to(env_d)
    found = locator.named_boxes(env_d, [n for n in ENTITY_NAMES if n != "block"])
    assert all(box is not None for box in found.values()), found
    x0, y0, x1, y1 = found["drawer handle"]
    dx0, dy0, dx1, dy1 = found["drawer"]
    assert dx0 <= x0 and dy0 <= y0 and x1 <= dx1 and y1 <= dy1  # the handle is part of the drawer


def test_generic_block_follows_the_state(env_d, locator):
    # No stack, none held: the block on the table nearest the TCP (red, near the robot).
    reset_to(env_d, red=(-0.05, -0.12), blue=(0.30, -0.05), pink=(-0.25, 0.09))
    assert locator.resolve(env_d, "block", None) == ("red block", None)
    # Blue stacked on red: blue is the object; red, under it, the stack target.
    state = scene_obs(red=(0.10, -0.10), blue=(0.10, -0.10))
    state[14] = L.BLOCK_REST_Z + 0.0402
    env_d.reset(options={"scene_obs": state})
    assert locator.resolve(env_d, "block", "block") == ("blue block", "red block")
    assert locator.resolve(env_d, "block", None) == ("blue block", None)
    with pytest.raises(ValueError, match="unknown entity"):
        locator.resolve(env_d, "teapot", None)


def test_one_segmentation_render_serves_both_entities(env_d, monkeypatch):
    calls = []
    original = SegmentationRenderer.render
    monkeypatch.setattr(SegmentationRenderer, "render", lambda self, data: calls.append(1) or original(self, data))
    obs = reset_to(env_d)
    detector = GroundTruthDetector()
    boxes = detector.boxes(obs, env_d, extract_entities("place it in the open drawer"))
    assert len(calls) == 1 and boxes["target"] is not None
    detector.close()


# -- the perturbed detector -----------------------------------------------------------------------
class FixedDetector:
    """Every entity at a fixed box (a stand-in for the simulator): "block" is the red one."""

    BOXES = {"red block": (100, 100, 120, 120), "blue block": (40, 40, 60, 60), "pink block": (150, 30, 170, 50),
             "drawer": (60, 140, 160, 180), "shelf": (40, 50, 80, 80)}

    def boxes(self, obs, env, entities):
        lookup = {**self.BOXES, "block": self.BOXES["red block"]}
        return {"object": lookup.get(entities.object), "target": lookup.get(entities.target)}

    def confusable(self, env, name):
        return CONFUSABLE.get(name, ())


def centre(box):
    return np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])


def test_perturbed_detector_statistics():
    n = 4000
    detector = PerturbedDetector(FixedDetector(), rng=0, jitter=0.1, size_jitter=0.2, miss_rate=0.2,
                                 wrong_object_rate=0.1, size=200)
    entities = Entities("block", "drawer", "")
    results = [detector.boxes({}, None, entities) for _ in range(n)]
    objects = [r["object"] for r in results]
    found = [b for b in objects if b is not None]
    assert abs(1 - len(found) / n - 0.2) < 0.03
    red = centre(FixedDetector.BOXES["red block"])
    others = [centre(FixedDetector.BOXES[c]) for c in ("blue block", "pink block")]
    wrong = [b for b in found if min(np.linalg.norm(centre(b) - o) for o in others) < np.linalg.norm(centre(b) - red)]
    assert abs(len(wrong) / len(found) - 0.1) < 0.03
    right = np.array([centre(b) for b in found if b not in wrong])
    assert np.allclose(right.mean(axis=0), red, atol=0.3)
    assert np.allclose(right.std(axis=0), 0.1 * 20, rtol=0.15)  # jitter x the box's 20 px
    widths = np.array([b[2] - b[0] for b in found if b not in wrong])
    assert abs(np.log(widths / 20).std() - 0.2) < 0.03
    targets = [r["target"] for r in results]
    assert abs(sum(t is None for t in targets) / n - 0.2) < 0.03  # roles err independently


def test_perturbed_detector_is_seeded():
    entities = Entities("red block", "shelf", "")

    def run(seed):
        detector = PerturbedDetector(FixedDetector(), rng=seed, size=200)
        return [detector.boxes({}, None, entities) for _ in range(200)]

    assert run(1) == run(1)
    assert run(1) != run(2)
    exact = PerturbedDetector(FixedDetector(), rng=0, jitter=0, size_jitter=0, miss_rate=0, wrong_object_rate=0)
    assert exact.boxes({}, None, entities) == FixedDetector().boxes({}, None, entities)


def test_perturbed_ground_truth_boxes_stay_in_the_image(env_d):
    obs = reset_to(env_d)
    detector = PerturbedDetector(GroundTruthDetector(), rng=0, jitter=2.0, miss_rate=0.0)
    for _ in range(5):
        box = detector.boxes(obs, env_d, Entities("red block", None, ""))["object"]
        assert box is None or (0 <= box[0] < box[2] <= 200 and 0 <= box[1] < box[3] <= 200)


# -- the mask -------------------------------------------------------------------------------------
def test_mask_image_values_and_positions():
    mask = mask_image({"object": (96, 46, 104, 54), "target": (10, 170, 30, 190)}, 200, 200)
    assert mask.dtype == np.float32 and mask.shape == (200, 200)
    side = 200 // 24  # 8
    assert np.all(mask[46:54, 96:104] == 1.0) and (mask == 1.0).sum() == side * side
    assert np.all(mask[176:184, 16:24] == 0.5) and (mask == 0.5).sum() == side * side
    assert (mask == 0).sum() == 200 * 200 - 2 * side * side


def test_mask_image_scales_clips_and_overlaps():
    mask = mask_image(((90, 90, 110, 110), None), 96, source_size=200)  # centre 100 -> 48
    assert np.argwhere(mask == 1.0).mean(axis=0).tolist() == [47.5, 47.5] and (mask == 1.0).sum() == 16
    corner = mask_image({"object": (0, 0, 2, 2), "target": None}, 48, 200)
    assert corner[:2, :2].sum() == 4 and corner.sum() == 4  # moved inside the image
    same = mask_image({"object": (50, 50, 60, 60), "target": (50, 50, 60, 60)}, 200, 200)
    assert set(np.unique(same)) == {0.0, 1.0}  # the object wins where they overlap
    assert not mask_image({"object": None, "target": None}, 24, 200).any()
    assert mask_image({"object": (100, 100, 101, 101), "target": None}, 20, 200).sum() == 1  # side at least 1


# -- the training-time boxes cache ------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_split(tmp_path_factory) -> Path:
    """100 frames of scene D pressing the button (the fake expert), every window labelled."""
    root = tmp_path_factory.mktemp("moo")
    config = CollectConfig(split="training", parts=(("D", 100),), seed=5, episode_len=100, coverage=1.0,
                           expert="fake_expert")
    collect_split(root, config, progress=False)
    return root


def rewrite_instruction(split_dir: Path, annotation: int, sentence: str) -> None:
    path = split_dir / calvin_format.LANG_DIR / calvin_format.LANG_FILE
    lang = np.load(path, allow_pickle=True).item()
    lang["language"]["ann"][annotation] = sentence
    calvin_format.save_npy(path, lang)


def test_boxes_cache_is_built_reused_and_rebuilt(tiny_split, monkeypatch):
    ds = CalvinDataset(tiny_split, "training")
    assert len(ds.annotations) >= 2
    boxes = build_boxes(ds, progress=False)
    assert boxes.size == 200 and len(boxes) == sum(a.end - a.start + 1 for a in ds.annotations)
    assert boxes.failed_frames == 0
    first = ds.annotations[0]
    assert boxes.entities(0).object == "button" and boxes.boxes(first.start)[0] is not None
    assert boxes.boxes(first.start)[1] is None  # the LED tasks have no target
    assert boxes.boxes(10**6) == (None, None)  # a frame in no window

    # The cached boxes are the env's at that frame.
    env = CalvinEnv("D", obs_mode="state")
    locator = EntityLocator(env.model)
    frame = ds.frame(first.end, keys=("robot_obs", "scene_obs"))
    env.reset(options=env_state(frame["robot_obs"], frame["scene_obs"], ds.block_order(first.end), env.layout))
    assert boxes.boxes(first.end) == locator.boxes(env, "button", None)

    # Unchanged data: reused without computing anything.
    monkeypatch.setattr(boxes_module, "window_boxes", lambda *a: pytest.fail("recomputed an up-to-date cache"))
    assert build_boxes(ds, progress=False).fingerprint == boxes.fingerprint
    monkeypatch.undo()

    # A changed instruction: rebuilt, with the new entities.
    rewrite_instruction(ds.dir, 0, "push the red block to the left")
    changed = CalvinDataset(tiny_split, "training")
    rebuilt = build_boxes(changed, progress=False)
    assert rebuilt.fingerprint != boxes.fingerprint and rebuilt.entities(0).object == "red block"
    assert rebuilt.boxes(first.end) == locator.boxes(env, "red block", None)
    assert EntityBoxes(rebuilt.path).boxes(first.end) == rebuilt.boxes(first.end)
    locator.close()
    env.close()


def test_boxes_build_resumes_from_its_checkpoint(tiny_split, tmp_path, monkeypatch):
    ds = CalvinDataset(tiny_split, "training")
    reference = build_boxes(ds, progress=False, path=tmp_path / "reference.npz")
    computed = []
    original = boxes_module.window_boxes

    def failing_after_one(ds_, annotation, locators):
        if computed:
            raise KeyboardInterrupt  # killed while on the second window
        computed.append(annotation)
        return original(ds_, annotation, locators)

    monkeypatch.setattr(boxes_module, "window_boxes", failing_after_one)
    path = tmp_path / "boxes.npz"
    with pytest.raises(KeyboardInterrupt):
        build_boxes(ds, progress=False, path=path, checkpoint_seconds=0)
    assert not path.exists() and (tmp_path / "boxes.partial.npz").exists()

    resumed = []
    monkeypatch.setattr(boxes_module, "window_boxes", lambda ds_, a, loc: resumed.append(a) or original(ds_, a, loc))
    finished = build_boxes(ds, progress=False, path=path)
    assert resumed == list(range(1, len(ds.annotations)))
    assert not (tmp_path / "boxes.partial.npz").exists()
    for key in ("annotation", "frame_id", "object_box", "target_box"):
        assert np.array_equal(getattr(finished, key), getattr(reference, key))


def test_env_state_reorders_blocks_and_clips_joints():
    scene = np.arange(24, dtype=float)
    scene[0:4] = [0.5, -0.002, -0.0015, 0.03]
    robot = np.zeros(15)
    robot[6] = -0.003
    state = env_state(robot, scene, ("pink", "blue", "red"), L.SCENES["A"])  # CALVIN's order in A
    assert state["scene_obs"][6:12].tolist() == list(range(18, 24))  # red first
    assert state["scene_obs"][18:24].tolist() == list(range(6, 12))  # pink last
    assert state["scene_obs"][0:4].tolist() == [L.SCENES["A"].slider_travel, 0.0, 0.0, 0.03]
    assert state["robot_obs"][6] == 0.0 and robot[6] == -0.003
