"""The WidowX data: the bridge-like training scenes (and what they must not hold), robot
demonstrations and video clips through the collector, the dataset, exact replay, workers,
resume after a kill, and bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from susie_bench.cli import main
from susie_bench.data import calvin_format
from susie_bench.collection.bridge import BridgeConfig, OutputDirError, collect, replay
from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError
from susie_bench.envs.widowx import training_scenes
from susie_bench.envs.widowx.env import WidowXEnv
from susie_bench.tasks.widowx import bridge
from susie_bench.text_encoder import embed
from susie_bench.envs.widowx.scene import SCENE_A, SCENE_B, SCENE_C, build_spec

sys.path.insert(0, str(Path(__file__).parent))
from conftest import kill_when  # noqa: E402
from test_data import assert_same_files  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ROBOT = dict(kind="robot", count=3, seed=5, image_size=48, max_steps=100)
VIDEO = dict(kind="video", count=2, seed=2, image_size=48, max_steps=20)


@pytest.fixture(scope="module")
def robot_split(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("bridge")
    collect(root, BridgeConfig(**ROBOT), progress=False)
    return root


@pytest.fixture(scope="module")
def video_split(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("video")
    collect(root, BridgeConfig(**VIDEO), progress=False)
    return root


# -- the training scenes ------------------------------------------------------------------------
def _textures(spec: mujoco.MjSpec) -> dict[str, bytes]:
    return {texture.name: bytes(texture.data) for texture in spec.textures}


def test_training_scenes_hold_none_of_scene_b_and_c_novelties():
    held_out = set(training_scenes.HELD_OUT_OBJECTS)
    assert {"ceramic_bowl", "toothpaste", "crayon"} <= held_out
    # scene B's and C's own textures (their tables, curtain, cloth, the wooden bowl's grain)
    novel = {}
    for scene in (SCENE_B, SCENE_C):
        own = _textures(build_spec(scene))
        novel.update({name: data for name, data in own.items()
                      if name not in _textures(build_spec(SCENE_A))})
    assert {"table_wood_texture", "curtain_texture", "gingham_texture"} <= set(novel)
    b_wood = np.array(training_scenes.HELD_OUT_TEXTURES["B table"][1])
    kinds = set()
    for k in range(training_scenes.SCENE_COUNT):
        scene = training_scenes.training_scene(k)
        assert not set(scene.objects) & held_out, (scene.name, scene.objects)
        assert set(scene.objects) <= set(training_scenes.TRAINING_OBJECTS)
        looks = training_scenes.scene_looks(k)
        for role, kind, colour in looks.textures:
            kinds.add(kind)
            assert kind in training_scenes.TEXTURE_KINDS and kind not in ("stripes", "gingham"), (scene.name, role, kind)
            if kind == "wood":
                assert np.linalg.norm(np.array(colour) - b_wood) >= training_scenes.MIN_COLOUR_DISTANCE, (scene.name, colour)
        spec = build_spec(scene)
        assert not set(_textures(spec).values()) & set(novel.values()), scene.name
        assert not {body.name for body in spec.bodies} & held_out
    kinds_of_scenes = {training_scenes.training_scene(k).description.split()[0] for k in range(training_scenes.SCENE_COUNT)}
    assert {"toy", "counter", "wooden"} <= kinds_of_scenes and len(kinds) >= 4


def test_training_scenes_are_envs_with_seeded_starts():
    env = WidowXEnv("bridge-5", obs_mode="state")
    try:
        first, info = env.reset(seed=1)
        again, _ = env.reset(seed=1)
        other, _ = env.reset(seed=2)
        assert np.array_equal(first["scene_obs"], again["scene_obs"])
        assert not np.array_equal(first["scene_obs"], other["scene_obs"])
        assert bridge.feasible_tasks(env.scene, info)
    finally:
        env.close()
    with pytest.raises(ValueError, match="bridge-<k>"):
        WidowXEnv("bridge-x")


def test_task_phrasings_are_bridge_style():
    task = bridge.TrainingTask("put_in", "carrot", "pot")
    sentences = bridge.phrasings(task)
    assert "put the carrot in the pot" in sentences and "put carrot into pot" in sentences
    assert len({s.split()[0] for s in sentences}) >= 3  # several phrasings: put, place, pick, move
    move = bridge.phrasings(bridge.TrainingTask("move", "tin", direction="left"))
    assert "push the can to the left" in move
    with pytest.raises(ValueError, match="family"):
        bridge.TrainingTask("stack", "carrot", "pot")


# -- robot demonstrations -----------------------------------------------------------------------
def test_robot_round_trip(robot_split):
    torch = pytest.importorskip("torch")
    from susie_bench.data.bridge_dataset import bridge_dataset

    ds = CalvinDataset(robot_split, "training")
    manifest = ds.manifest
    assert manifest["format"] == "bridge" and manifest["actions"] and manifest["complete"]
    records = [manifest["trajectories"][f"{k:07d}"] for k in range(3)]
    assert ds.episodes == [(r["start"], r["end"]) for r in records]
    assert [r["start"] for r in records] == [0, 101, 202]  # trajectory k starts at k * (max_steps + 1)
    for record, ann in zip(records, ds.annotations):
        assert (ann.start, ann.end, ann.instruction, ann.task) == (
            record["start"], record["end"], record["instruction"], record["family"])
        task = next(t for t in bridge.all_tasks(training_scenes.training_scene(int(record["scene"].split("-")[1])))
                    if t.name == record["task"])
        assert record["instruction"] in bridge.phrasings(task)
    frame = ds.frame(records[0]["start"] + 1, keys=None)
    assert {k: (v.shape, v.dtype) for k, v in frame.items()} == {
        "rgb_static": ((48, 48, 3), np.uint8), "robot_obs": ((14,), np.float64),
        "scene_obs": ((7 * len(training_scenes.training_scene(int(records[0]["scene"].split("-")[1])).objects),),
                      np.float64),
        "actions": ((7,), np.float32)}
    episode = ds.episode(0, keys=("actions",))["actions"]
    assert np.all(np.abs(episode[:, :3]) <= 0.05) and np.all((episode[:, 6] >= 0) & (episode[:, 6] <= 1))
    assert np.array_equal(episode[-1, :6], np.zeros(6))  # the last frame's action holds still

    recorded, replayed = replay(robot_split / "training", 1)
    assert len(recorded) == len(replayed)
    for a, b in zip(recorded, replayed):  # reset to the recorded placement + its actions: bit for bit
        assert np.array_equal(a["robot_obs"], b["robot_obs"]) and np.array_equal(a["scene_obs"], b["scene_obs"])

    samples = bridge_dataset(robot_split, cache=False)
    assert len(samples) == len(ds)
    sample = samples[3]
    assert sample["actions"].shape == (4, 7) and sample["has_actions"] and sample["rgb_static"].shape == (3, 48, 48)
    assert 11 <= sample["goal_offset"] <= 13 and sample["instruction"] == records[0]["instruction"]
    np.testing.assert_array_equal(sample["actions"].numpy(), ds.frames(range(3, 7), ("actions",))["actions"])
    assert isinstance(sample["rgb_static"], torch.Tensor)


def test_two_workers_and_a_resume_after_sigkill_give_identical_bytes(robot_split, tmp_path):
    two = tmp_path / "two"
    collect(two, BridgeConfig(**ROBOT), workers=2, progress=False)
    assert_same_files(two, robot_split)

    out = tmp_path / "killed"
    args = ["collect", "--env", "bridge-like", "--trajectories", "3", "--seed", "5", "--image-size", "48",
            "--max-steps", "100", "--out", str(out), "--no-progress"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    process = subprocess.Popen([sys.executable, "-m", "susie_bench.cli", *args], env=env, cwd=tmp_path,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    manifest = out / "training" / calvin_format.MANIFEST_FILE
    kill_when(process, lambda: manifest.exists() and len(json.loads(manifest.read_text())["trajectories"]) >= 1,
              "collection", timeout=120)
    stored = json.loads(manifest.read_text())
    assert not stored["complete"] and len(stored["trajectories"]) < 3
    with pytest.raises(DatasetError, match="not complete"):
        CalvinDataset(out, "training")
    assert main([*args, "--resume"]) == 0
    assert_same_files(out, robot_split)


# -- video clips --------------------------------------------------------------------------------
def test_video_clips_have_captions_and_no_actions(video_split):
    pytest.importorskip("torch")
    from susie_bench.data.bridge_dataset import bridge_dataset, split_kind

    ds = CalvinDataset(video_split, "training")
    assert ds.manifest["format"] == "video" and ds.manifest["actions"] is False
    assert split_kind(video_split) == "video"
    for number in range(2):
        frame = ds.frame(ds.episodes[number][0], keys=None)
        assert set(frame) == {"rgb_static"}  # no actions, no robot state
        assert ds.annotations[number].instruction and ds.episodes[number] == (
            ds.annotations[number].start, ds.annotations[number].end)
    records = list(ds.manifest["trajectories"].values())
    assert all(r["family"] in __import__("susie_bench.envs.widowx.hand", fromlist=["FAMILIES"]).FAMILIES
               for r in records)
    samples = bridge_dataset(video_split, cache=False)
    sample = samples[0]
    assert "actions" not in sample and "robot_obs" not in sample and not sample["has_actions"]
    assert sample["goal_rgb_static"].shape == (3, 48, 48) and sample["instruction"]
    first = ds.frame(ds.episodes[0][0], keys=("rgb_static",))["rgb_static"]
    last = ds.frame(ds.episodes[0][1], keys=("rgb_static",))["rgb_static"]
    assert not np.array_equal(first, last)  # the hand did something


def test_video_clips_may_show_the_objects_the_robot_data_lacks():
    from susie_bench.envs.widowx import hand

    assert set(training_scenes.HELD_OUT_OBJECTS) <= set(hand.NAMES)
    assert {"toothpaste", "crayon"} <= set(hand.HELD) and "ceramic_bowl" in hand.CONTAINERS


# -- bad input ----------------------------------------------------------------------------------
def test_bad_input_is_refused(tmp_path, capsys, robot_split):
    for bad, match in ((dict(kind="audio"), "kind"), (dict(count=0), "count"), (dict(image_size=8), "image_size"),
                       (dict(families=("juggle",)), "families"), (dict(max_steps=1), "max_steps")):
        with pytest.raises(ValueError, match=match):
            BridgeConfig(**bad)
    assert main(["collect", "--env", "bridge-like", "--frames", "10", "--out", str(tmp_path / "a")]) == 2
    assert "--frames" in capsys.readouterr().err
    assert main(["collect", "--env", "video", "--families", "put_on", "--out", str(tmp_path / "b")]) == 2
    assert main(["collect", "--env", "calvin-A", "--trajectories", "3", "--out", str(tmp_path / "c")]) == 2
    with pytest.raises(OutputDirError, match="not empty"):
        collect(robot_split, BridgeConfig(**ROBOT), progress=False)
    with pytest.raises(OutputDirError, match="different settings"):
        collect(robot_split, BridgeConfig(**{**ROBOT, "seed": 6}), resume=True, progress=False)
    from susie_bench.data.bridge_dataset import split_kind

    (tmp_path / "calvin" / "training").mkdir(parents=True)
    (tmp_path / "calvin" / "training" / calvin_format.MANIFEST_FILE).write_text(json.dumps({"format": "calvin"}))
    with pytest.raises(DatasetError, match="not WidowX data"):
        split_kind(tmp_path / "calvin")
    with pytest.raises(ValueError, match="integer >= 0"):
        training_scenes.training_scene(-1)
    assert embed(["x"]).shape == (1, 384)  # the collector embeds its instructions with the bundled encoder
