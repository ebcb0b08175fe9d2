"""Play data in CALVIN's layout: collection, the reader (ours and CALVIN's own files), the torch
training samples, resume and worker determinism, exact replay, and bad input."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))  # fake_expert lives beside the tests

from susie_bench.cli import main
from susie_bench.data import calvin_format
from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError
from susie_bench.collection.calvin import (
    CollectConfig,
    OutputDirError,
    collect_split,
    parse_scene,
    zero_shot_configs,
)
from susie_bench.envs.calvin.env import CalvinEnv
from susie_bench.text_encoder import embed

from conftest import kill_when

REPO = Path(__file__).resolve().parents[1]
FAKE_EXPERT = "fake_expert"
SMALL = {"split": "training", "parts": (("A", 150),), "seed": 3, "episode_len": 50, "expert": FAKE_EXPERT}


def assert_same_files(root: Path, reference: Path) -> None:
    """Every file under ``root`` has the bytes of the same file under ``reference`` (the packed
    training cache aside), and no file is missing on either side."""
    def files(base: Path) -> dict[str, Path]:
        return {str(p.relative_to(base)): p for p in base.rglob("*") if p.is_file() and ".packed" not in p.parts}

    ours, theirs = files(root), files(reference)
    assert sorted(ours) == sorted(theirs)
    differing = [name for name in sorted(ours) if ours[name].read_bytes() != theirs[name].read_bytes()]
    assert not differing, f"{len(differing)} files differ: {differing[:10]}"


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory) -> Path:
    """150 frames of scene A in three recordings, by the fake expert, one process."""
    root = tmp_path_factory.mktemp("small")
    collect_split(root, CollectConfig(**SMALL), progress=False)
    return root


# -- CALVIN's own files ---------------------------------------------------------------------------
def write_calvin_fixture(root: Path) -> dict:
    """A tiny dataset exactly as CALVIN ships it: np.savez per frame (with CALVIN's tactile keys),
    ids that start far from 0 with a gap between recordings, pickled index files, both splits."""
    rng = np.random.default_rng(0)
    recordings = {"training": [(358482, 358491), (360000, 360005)], "validation": [(0, 7)]}
    truth = {}
    for split, ranges in recordings.items():
        split_dir = root / split
        (split_dir / "lang_annotations").mkdir(parents=True)
        for start, end in ranges:
            for i in range(start, end + 1):
                frame = {
                    "actions": rng.normal(size=7), "rel_actions": rng.uniform(-1, 1, 7),
                    "robot_obs": rng.normal(size=15), "scene_obs": rng.normal(size=24),
                    "rgb_static": rng.integers(0, 256, (200, 200, 3), dtype=np.uint8),
                    "rgb_gripper": rng.integers(0, 256, (84, 84, 3), dtype=np.uint8),
                    "rgb_tactile": np.zeros((160, 120, 6), np.uint8),
                    "depth_static": rng.uniform(0, 5, (200, 200)).astype(np.float32),
                    "depth_gripper": rng.uniform(0, 1, (84, 84)).astype(np.float32),
                    "depth_tactile": np.zeros((160, 120, 2), np.float32),
                }
                frame["rel_actions"][6] = frame["actions"][6] = 1.0
                np.savez(split_dir / f"episode_{i:07d}.npz", **frame)
                truth[(split, i)] = frame
        np.save(split_dir / "ep_start_end_ids.npy", np.array(ranges))
        scene = "calvin_scene_A" if split == "training" else "calvin_scene_D"
        np.save(split_dir / "scene_info.npy", {scene: [ranges[0][0], ranges[-1][1]]})
        indx = [(ranges[0][0] + 1, ranges[0][0] + 6)] + ([(ranges[1][0], ranges[1][1])] if len(ranges) > 1 else [])
        lang = {"language": {"ann": ["open the drawer", "lift the red block"][:len(indx)],
                             "task": ["open_drawer", "lift_red_block_table"][:len(indx)],
                             "emb": rng.normal(size=(len(indx), 1, 384)).astype(np.float32)},
                "info": {"episodes": [], "indx": indx}}
        np.save(split_dir / "lang_annotations" / "auto_lang_ann.npy", lang)
    return truth


def test_reads_calvin_layout(tmp_path):
    truth = write_calvin_fixture(tmp_path)
    ds = CalvinDataset(tmp_path, "training")
    assert ds.episodes == [(358482, 358491), (360000, 360005)]  # inclusive ranges
    assert len(ds) == 16 and ds.frame_ids[0] == 358482 and ds.frame_ids[-1] == 360005
    assert ds.manifest is None  # CALVIN's data carries no manifest
    frame = ds.frame(358485)
    assert set(frame) == {"actions", "rel_actions", "robot_obs", "scene_obs", "rgb_static", "rgb_gripper"}
    for key, value in frame.items():
        np.testing.assert_array_equal(value, truth[("training", 358485)][key])
    assert "depth_tactile" in ds.frame(358485, keys=None)
    assert ds.episode_of(360003) == 1 and ds.scene_of(360003) == "calvin_scene_A"
    with pytest.raises(IndexError):
        ds.episode_of(359000)  # in the gap between recordings
    assert ds.block_order(358485) == ("pink", "blue", "red")  # scene A's file order, not ours
    episode = ds.episode(1, keys=("rgb_static", "scene_obs"))
    assert episode["rgb_static"].shape == (6, 200, 200, 3) and episode["scene_obs"].shape == (6, 24)
    ann = ds.annotations[0]
    assert (ann.start, ann.end, ann.task, ann.instruction) == (358483, 358488, "open_drawer", "open the drawer")
    assert ann.embedding.shape == (384,)
    assert ds.window(0, keys=("actions",))["actions"].shape == (6, 7)

    val = CalvinDataset(tmp_path, "validation")
    assert val.episodes == [(0, 7)] and val.scene_of(3) == "calvin_scene_D"
    assert val.block_order(3) == ("red", "blue", "pink")


# -- our writer -----------------------------------------------------------------------------------
def test_collection_round_trip(small_dataset):
    ds = CalvinDataset(small_dataset, "training")
    assert ds.episodes == [(0, 49), (50, 99), (100, 149)]
    assert ds.scene_info == {"calvin_scene_A": [0, 149]}
    assert ds.manifest["complete"] and ds.block_order(0) == ("red", "blue", "pink")
    frame = ds.frame(7, keys=None)
    shapes = {k: (v.shape, v.dtype) for k, v in frame.items()}
    assert shapes == {
        "actions": ((7,), np.float64), "rel_actions": ((7,), np.float64), "robot_obs": ((15,), np.float64),
        "scene_obs": ((24,), np.float64), "rgb_static": ((200, 200, 3), np.uint8),
        "rgb_gripper": ((84, 84, 3), np.uint8),
    }
    for number in range(len(ds.episodes)):
        ep = ds.episode(number, keys=("actions", "rel_actions", "robot_obs"))
        # absolute action t = TCP pose of frame t + 1, gripper command = the relative one
        np.testing.assert_array_equal(ep["actions"][:-1, :6], ep["robot_obs"][1:, :6])
        np.testing.assert_array_equal(ep["actions"][:, 6], ep["rel_actions"][:, 6])
        assert np.all(np.abs(ep["rel_actions"]) <= 1) and set(np.unique(ep["rel_actions"][:, 6])) <= {-1.0, 1.0}
    assert ds.annotations, "the fake expert completes tasks"
    records = ds.manifest["episodes"]
    for ann in ds.annotations:
        assert 1 <= ann.end - ann.start + 1 <= 64 and ann.task in ("turn_on_led", "turn_off_led")
        assert ds.episode_of(ann.start) == ds.episode_of(ann.end)
        np.testing.assert_allclose(ann.embedding, embed([ann.instruction])[0])
        # the window ends on the frame where the LED has just changed
        led = ds.frames([ann.end - 1, ann.end], keys=("scene_obs",))["scene_obs"][:, 5]
        assert led[1] == (ann.task == "turn_on_led") and led[0] != led[1]
    candidates = {(w["start"], w["end"], w["task"], w["ann"]) for r in records.values() for w in r["windows"]}
    labelled = {(a.start, a.end, a.task, a.instruction) for a in ds.annotations}
    assert labelled < candidates  # a subset of the completed tasks is labelled ...
    assert abs(ds.labelled_fraction() - 0.35) < 0.05  # ... to cover about 35% of the frames


def test_annotations_are_exactly_calvins_format(small_dataset):
    lang = np.load(small_dataset / "training" / "lang_annotations" / "auto_lang_ann.npy", allow_pickle=True).item()
    assert set(lang) == {"language", "info"}
    assert set(lang["language"]) == {"ann", "task", "emb"} and set(lang["info"]) == {"episodes", "indx"}
    n = len(lang["language"]["ann"])
    assert n > 0 and all(isinstance(s, str) for s in lang["language"]["ann"] + lang["language"]["task"])
    emb = lang["language"]["emb"]
    assert emb.shape == (n, 1, 384) and emb.dtype == np.float32
    assert all(isinstance(p, tuple) and len(p) == 2 and all(isinstance(v, int) for v in p)
               for p in lang["info"]["indx"])
    ids = np.load(small_dataset / "training" / "ep_start_end_ids.npy")
    assert ids.dtype == np.int64 and ids.shape == (3, 2)
    scene_info = np.load(small_dataset / "training" / "scene_info.npy", allow_pickle=True).item()
    assert scene_info == {"calvin_scene_A": [0, 149]}


def test_replay_of_recorded_rel_actions_is_exact(small_dataset):
    ds = CalvinDataset(small_dataset, "training")
    env = CalvinEnv("A", obs_mode="state")
    try:
        for number in range(len(ds.episodes)):
            ep = ds.episode(number, keys=("rel_actions", "robot_obs", "scene_obs"))
            obs, _ = env.reset(options={"robot_obs": ep["robot_obs"][0], "scene_obs": ep["scene_obs"][0]})
            robot, scene = [obs["robot_obs"]], [obs["scene_obs"]]
            for action in ep["rel_actions"][:-1]:
                obs, *_ = env.step(action)
                robot.append(obs["robot_obs"])
                scene.append(obs["scene_obs"])
            np.testing.assert_allclose(np.array(robot), ep["robot_obs"], rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.array(scene), ep["scene_obs"], rtol=0, atol=1e-12)
    finally:
        env.close()


def test_two_workers_write_the_same_bytes(small_dataset, tmp_path):
    collect_split(tmp_path, CollectConfig(**SMALL), workers=2, progress=False)
    assert_same_files(tmp_path, small_dataset)


def test_resume_after_sigkill_gives_identical_bytes(small_dataset, tmp_path):
    out = tmp_path / "killed"
    args = ["collect", "--env", "calvin-A", "--frames", "150", "--episode-len", "50", "--seed", "3",
            "--expert", FAKE_EXPERT, "--out", str(out), "--no-progress"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(Path(__file__).parent)])}
    process = subprocess.Popen([sys.executable, "-m", "susie_bench.cli", *args], env=env, cwd=tmp_path,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    manifest = out / "training" / calvin_format.MANIFEST_FILE
    middle_of_episode_1 = out / "training" / "episode_0000060.npz"
    kill_when(process, middle_of_episode_1.exists, "collection")
    stored = json.loads(manifest.read_text())
    assert stored["complete"] is False and len(stored["episodes"]) < 3
    with pytest.raises(DatasetError, match="not complete"):
        CalvinDataset(out, "training")
    assert main([*args[:-1], "--workers", "2", "--resume", "--no-progress"]) == 0, process.stderr.read()
    assert_same_files(out, small_dataset)


def test_zero_shot_collection(tmp_path, capsys):
    training, validation = zero_shot_configs(1000, 100, seed=1, episode_len=300)
    assert training.parts == (("A", 334), ("B", 333), ("C", 333)) and training.frames == 1000
    assert validation.parts == (("D", 100),) and validation.first_index == 1000
    args = ["collect", "--zero-shot", "--frames", "60", "--val-frames", "20", "--episode-len", "20",
            "--expert", FAKE_EXPERT, "--out", str(tmp_path), "--no-progress"]
    assert main(args) == 0
    train, val = CalvinDataset(tmp_path, "training"), CalvinDataset(tmp_path, "validation")
    assert train.scene_info == {"calvin_scene_A": [0, 19], "calvin_scene_B": [20, 39], "calvin_scene_C": [40, 59]}
    assert val.episodes == [(60, 79)] and val.scene_info == {"calvin_scene_D": [60, 79]}
    assert main(args) == 2 and "--resume" in capsys.readouterr().err  # never overwritten
    assert main([*args, "--resume"]) == 0  # a complete collection resumes to itself
    assert train.manifest["config"]["coverage"] == 0.35
    assert main([*args[:-3], "--coverage", "1", "--out", str(tmp_path / "all"), "--no-progress"]) == 0
    labelled_all = CalvinDataset(tmp_path / "all", "training")
    assert labelled_all.manifest["config"]["coverage"] == 1.0
    assert len(labelled_all.annotations) >= len(train.annotations)


# -- training samples -----------------------------------------------------------------------------
@pytest.mark.parametrize("cache", [True, False])
def test_torch_samples(small_dataset, cache, tmp_path):
    torch = pytest.importorskip("torch")
    from susie_bench.data.torch_dataset import CalvinTrainingDataset

    ds = CalvinTrainingDataset(small_dataset, action_chunk=4, goal_range=(0, 25), cache=cache,
                               cache_dir=tmp_path / "packed")
    raw = ds.ds
    assert len(ds) == 150
    sample = ds[10]
    assert sample["rgb_static"].shape == (3, 200, 200) and sample["rgb_static"].dtype == torch.uint8
    assert sample["rgb_gripper"].shape == (3, 84, 84) and sample["goal_rgb_static"].shape == (3, 200, 200)
    assert sample["actions"].shape == (4, 7) and sample["lang_emb"].shape == (384,)
    np.testing.assert_array_equal(sample["actions"].numpy(), raw.frames(range(10, 14), ("rel_actions",))["rel_actions"].astype(np.float32))
    goal = raw.frame(10 + sample["goal_offset"], ("rgb_static",))["rgb_static"]
    np.testing.assert_array_equal(sample["goal_rgb_static"].permute(1, 2, 0).numpy(), goal)
    # the last frame of a recording: actions padded with its last action, goal clipped to it
    last = ds[49]
    expected = raw.frame(49, ("rel_actions",))["rel_actions"].astype(np.float32)
    np.testing.assert_array_equal(last["actions"].numpy(), np.tile(expected, (4, 1)))
    assert last["goal_offset"] == 0
    offsets = {ds[0]["goal_offset"] for _ in range(200)}
    assert offsets <= set(range(25)) and len(offsets) > 10
    labelled = [ds[k]["has_language"] for k in range(len(ds))]
    assert 0.2 < np.mean(labelled) < 0.5

    subgoals = CalvinTrainingDataset(small_dataset, goal_range=(20, 21), labelled_only=True, cache=cache,
                                     cache_dir=tmp_path / "packed")
    assert len(subgoals) == sum(a.end - a.start + 1 for a in raw.annotations)
    for k in range(len(subgoals)):
        s = subgoals[k]
        ann = next(a for a in raw.annotations if a.start <= s["frame_id"] <= a.end and a.instruction == s["instruction"])
        assert s["has_language"] and s["frame_id"] + s["goal_offset"] == min(s["frame_id"] + 20, ann.end)


def test_packed_cache_is_reused_and_rebuilt_when_the_data_changes(small_dataset, tmp_path):
    from susie_bench.data.packed import build_packed

    ds = CalvinDataset(small_dataset, "training")
    packed = build_packed(ds, ["rgb_static", "rel_actions"], tmp_path / "p")
    np.testing.assert_array_equal(packed.get("rgb_static", [42]), ds.frames([42], ("rgb_static",))["rgb_static"])
    mtime = (tmp_path / "p" / "meta.json").stat().st_mtime_ns
    assert build_packed(ds, ["rgb_static", "rel_actions"], tmp_path / "p").meta == packed.meta
    assert (tmp_path / "p" / "meta.json").stat().st_mtime_ns == mtime
    assert len(pickle.dumps(packed)) < 1000  # DataLoader workers reopen the files by path
    os.utime(ds.frame_path(5))  # a touched frame file changes the fingerprint
    rebuilt = build_packed(ds, ["rgb_static", "rel_actions"], tmp_path / "p")
    assert rebuilt.meta["fingerprint"] != packed.meta["fingerprint"]


def test_a_killed_builds_temporary_is_removed_and_a_live_ones_kept(small_dataset, tmp_path, caplog):
    import subprocess
    import sys

    from susie_bench.data.packed import build_packed

    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale, live = tmp_path / f".p.{int(gone.stdout)}.tmp", tmp_path / f".p.{os.getppid()}.tmp"
    for tmp in (stale, live):
        (tmp / "sub").mkdir(parents=True)
        (tmp / "sub" / "rgb_static.npy").write_bytes(b"x" * 100)
    build_packed(CalvinDataset(small_dataset, "training"), ["rel_actions"], tmp_path / "p")
    assert not stale.exists() and live.exists() and str(stale) in caplog.text


def test_packing_bar_shows_only_when_asked(small_dataset, tmp_path, capsys):
    from susie_bench.data.torch_dataset import CalvinTrainingDataset

    CalvinTrainingDataset(small_dataset, cache_dir=tmp_path / "quiet")
    assert "packing" not in capsys.readouterr().err
    CalvinTrainingDataset(small_dataset, cache_dir=tmp_path / "shown", progress=True)
    assert "packing" in capsys.readouterr().err


# -- bad input ------------------------------------------------------------------------------------
def test_truncated_or_missing_files_are_named(tmp_path):
    write_calvin_fixture(tmp_path)
    split = tmp_path / "training"
    path = split / "episode_0358484.npz"
    path.write_bytes(path.read_bytes()[:5000])
    ds = CalvinDataset(tmp_path, "training")
    with pytest.raises(DatasetError, match="episode_0358484.npz"):
        ds.frame(358484)
    (split / "episode_0358486.npz").unlink()
    with pytest.raises(DatasetError, match="episode_0358486.npz.*not found"):
        ds.frame(358486)
    (split / "episode_0358487.npz").write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="episode_0358487.npz"):
        ds.frame(358487)
    with pytest.raises(DatasetError, match="missing keys"):
        ds.frame(358490, keys=("rgb_static", "no_such_key"))
    lang = split / "lang_annotations" / "auto_lang_ann.npy"
    lang.write_bytes(lang.read_bytes()[:100])
    with pytest.raises(DatasetError, match="auto_lang_ann.npy"):
        CalvinDataset(tmp_path, "training")
    (split / "ep_start_end_ids.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(DatasetError, match="ep_start_end_ids.npy"):
        CalvinDataset(tmp_path, "training")
    with pytest.raises(DatasetError, match="no such split"):
        CalvinDataset(tmp_path, "testing")


def test_bad_collection_arguments(tmp_path, capsys, small_dataset):
    with pytest.raises(ValueError, match="unknown CALVIN scene"):
        parse_scene("calvin-E")
    with pytest.raises(ValueError, match="unknown split"):
        CollectConfig(split="test", parts=(("A", 10),))
    assert main(["collect", "--env", "calvin-E", "--frames", "10", "--out", str(tmp_path / "x")]) == 2
    assert "unknown CALVIN scene" in capsys.readouterr().err
    assert main(["collect", "--frames", "10", "--out", str(tmp_path / "x")]) == 2
    assert main(["collect", "--zero-shot", "--env", "calvin-A", "--frames", "10", "--out", str(tmp_path / "x")]) == 2
    assert main(["collect", "--env", "calvin-A", "--frames", "10", "--coverage", "1.5", "--out", str(tmp_path / "x")]) == 2
    assert "coverage must lie in [0, 1], got 1.5" in capsys.readouterr().err
    with pytest.raises(OutputDirError, match="not empty"):  # an existing collection is never overwritten
        collect_split(small_dataset, CollectConfig(**SMALL), progress=False)
    with pytest.raises(OutputDirError, match="different settings"):
        collect_split(small_dataset, CollectConfig(**{**SMALL, "seed": 4}), resume=True, progress=False)


def test_unknown_task_from_the_expert_is_named(tmp_path, monkeypatch):
    import fake_expert

    monkeypatch.setattr(fake_expert, "feasible_tasks", lambda env: ["open_the_fridge"])
    with pytest.raises(ValueError, match="unknown CALVIN task 'open_the_fridge'"):
        collect_split(tmp_path, CollectConfig(**{**SMALL, "parts": (("A", 10),)}), progress=False)
    with pytest.raises(DatasetError, match="not complete"):  # the failed collection is not a dataset
        CalvinDataset(tmp_path, "training")


def test_physics_blow_up_re_records_the_episode(tmp_path, monkeypatch):
    from susie_bench.collection import calvin as collect
    from susie_bench.envs.physics import PhysicsError

    original = collect.run_episode

    def blow_up_first_attempt(env, job, config, split_dir, on_frames, attempt=0):
        if attempt == 0 and job.episode == 1:
            raise PhysicsError("simulated blow-up")
        return original(env, job, config, split_dir, on_frames, attempt)

    monkeypatch.setattr(collect, "run_episode", blow_up_first_attempt)
    collect_split(tmp_path, CollectConfig(**{**SMALL, "parts": (("A", 40),), "episode_len": 20}), progress=False)
    ds = CalvinDataset(tmp_path, "training")
    assert [r["attempt"] for r in ds.manifest["episodes"].values()] == [0, 1]
    assert len(ds) == 40


# -- the real expert --------------------------------------------------------------------------------
def test_real_expert_collection(tmp_path):
    pytest.importorskip("susie_bench.experts.calvin.expert")
    collect_split(tmp_path, CollectConfig(split="validation", parts=(("D", 150),), seed=0, episode_len=150),
                  progress=False)
    ds = CalvinDataset(tmp_path, "validation")
    assert ds.episodes == [(0, 149)] and ds.scene_info == {"calvin_scene_D": [0, 149]}
    assert ds.manifest["episodes"]["0000000"]["tasks_completed"] + ds.manifest["episodes"]["0000000"]["tasks_failed"] >= 1


def test_shelf_starts_begin_from_calvins_evaluation_states():
    from susie_bench.experts.calvin import symbolic_state
    from susie_bench.collection.calvin import _start_state

    env = CalvinEnv(scene="B", obs_mode="state")
    rng = np.random.default_rng(0)
    places = []
    for k in range(6):
        start = _start_state(env, k, rng, shelf_starts=1.0)
        env.reset(options=start)
        state = symbolic_state(env)
        places.append([state[block] for block in ("red_block", "blue_block", "pink_block")])
    # Every evaluation start has one or two blocks on the table, the rest on the shelf.
    assert all(p.count("table") in (1, 2) and p.count("table") + p.count("slider_left") + p.count("slider_right") == 3
               for p in places), places


def test_later_settings_keep_earlier_manifests_and_are_checked():
    plain = CollectConfig(**SMALL).to_json()
    assert "shelf_starts" not in plain
    assert CollectConfig(**SMALL, shelf_starts=0.5).to_json()["shelf_starts"] == 0.5
    with pytest.raises(ValueError, match="shelf_starts"):
        CollectConfig(**SMALL, shelf_starts=1.5)


@pytest.mark.slow
def test_real_expert_coverage_near_35_percent(tmp_path):
    pytest.importorskip("susie_bench.experts.calvin.expert")
    collect_split(tmp_path, CollectConfig(split="training", parts=(("D", 6000),), seed=0, episode_len=1000),
                  workers=2, progress=False)
    ds = CalvinDataset(tmp_path, "training")
    assert len(ds.annotations) > 20
    assert 0.28 < ds.labelled_fraction() < 0.40, ds.labelled_fraction()
    tasks = {a.task for a in ds.annotations}
    assert len(tasks) > 10


def test_image_rmse_over_all_pixels_or_a_mask():
    from susie_bench.data.images import rmse

    a = np.zeros((2, 2, 3), dtype=np.uint8)
    b = a.copy()
    b[0, 0] = 200  # one pixel differs by 200 in every channel
    assert rmse(a, a) == 0.0
    assert rmse(a, b) == pytest.approx(np.sqrt(200 ** 2 / 4))  # uint8 does not wrap
    mask = np.zeros((2, 2), dtype=bool)
    assert np.isnan(rmse(a, b, mask))
    mask[0, 0] = True
    assert rmse(a, b, mask) == pytest.approx(200.0)


def test_a_parallel_pack_equals_a_serial_one(small_dataset, tmp_path, monkeypatch):
    from susie_bench.data import packed as packed_module

    ds = CalvinDataset(small_dataset, "training")
    monkeypatch.setattr(packed_module, "PACK_CHUNK", 7)  # several chunks for the two processes
    keys = ["rgb_static", "rel_actions", "robot_obs"]
    serial = packed_module.build_packed(ds, keys, tmp_path / "serial", workers=1)
    parallel = packed_module.build_packed(ds, keys, tmp_path / "parallel", workers=2)
    for key in keys:
        np.testing.assert_array_equal(serial.arrays[key], parallel.arrays[key])
    np.testing.assert_array_equal(parallel.get("rel_actions", ds.frame_ids),
                                  ds.frames(ds.frame_ids, ("rel_actions",))["rel_actions"])


# -- supplements: favoured tasks, and merging collections ---------------------------------------------
def test_favoured_tasks_are_picked_eight_times_as_often_and_named_in_the_settings():
    from susie_bench.collection.calvin import _next_task

    class Agent:
        def reset(self, instruction):
            pass

    sentences = {"open_drawer": ["open the drawer"], "turn_on_led": ["turn on the led"]}
    picks = [_next_task(Agent(), ["open_drawer", "turn_on_led"], sentences, np.random.default_rng(k), ("turn_on_led",),
                        ValueError)[0] for k in range(900)]
    assert 0.84 < picks.count("turn_on_led") / len(picks) < 0.94  # 8 / 9
    plain = CollectConfig(**SMALL)
    assert "favour" not in plain.to_json()  # earlier collections keep their manifests and fingerprints
    assert CollectConfig(**SMALL, favour=["turn_on_led"]).to_json()["favour"] == ["turn_on_led"]
    with pytest.raises(ValueError, match="turn_on_lde"):
        CollectConfig(**SMALL, favour=["turn_on_lde"])


def test_merged_collections_keep_one_range_per_scene_and_every_frames_bytes(tmp_path, capsys):
    common = ["--zero-shot", "--episode-len", "40", "--expert", FAKE_EXPERT, "--coverage", "1", "--no-progress"]
    assert main(["collect", *common, "--frames", "240", "--val-frames", "40", "--out", str(tmp_path / "main")]) == 0
    assert main(["collect", *common, "--frames", "120", "--val-frames", "0", "--seed", "2", "--favour", "turn_on_led",
                 "--out", str(tmp_path / "extra")]) == 0
    assert not (tmp_path / "extra" / "validation").exists()
    capsys.readouterr()
    assert main(["merge-data", str(tmp_path / "main"), str(tmp_path / "extra"), "--out", str(tmp_path / "all")]) == 0
    assert "task windows" in capsys.readouterr().out
    sources = [CalvinDataset(tmp_path / name, "training") for name in ("main", "extra")]
    merged = CalvinDataset(tmp_path / "all", "training")
    assert merged.scene_info == {"calvin_scene_A": [0, 119], "calvin_scene_B": [120, 239],
                                 "calvin_scene_C": [240, 359]}
    assert len(merged) == 360 and len(merged.annotations) == sum(len(ds.annotations) for ds in sources) > 0
    # scene A: the main collection's 80 frames, then the supplement's 40
    main_a, extra_a = sources[0].scene_info["calvin_scene_A"], sources[1].scene_info["calvin_scene_A"]
    pairs = [(sources[0], main_a[0] + k, k) for k in range(80)] + [(sources[1], extra_a[0] + k, 80 + k) for k in range(40)]
    for ds, old, new in pairs:
        assert ds.frame_path(old).read_bytes() == merged.frame_path(new).read_bytes()
    for ann in merged.annotations:  # windows lie within recordings of one scene
        assert merged.episode_of(ann.start) == merged.episode_of(ann.end)
    validation = CalvinDataset(tmp_path / "all", "validation")
    assert validation.episodes[0][0] == 360 and len(validation) == 40
    assert merged.fingerprint() not in {ds.fingerprint() for ds in sources}
    from susie_bench.collection.calvin import windows_per_task

    counts = [windows_per_task(tmp_path / name / "training") for name in ("main", "extra", "all")]
    for task, by_scene in counts[2].items():
        for scene, (completed, labelled) in by_scene.items():
            assert labelled == sum(c[task].get(scene, (0, 0))[1] for c in counts[:2])
    assert main(["merge-data", str(tmp_path / "main"), str(tmp_path / "extra"), "--out", str(tmp_path / "all")]) == 2
    assert main(["merge-data", str(tmp_path / "main"), "--out", str(tmp_path / "one")]) == 2
    assert not (tmp_path / "one").exists()
