"""LeRobotDataset v3.0 export and import (susie_bench.data.lerobot): CALVIN play data, bridge-like
demonstrations and video clips exported and read back with pyarrow and PyAV against our files,
lerobot-doctor's CI gate, determinism, the import back into CALVIN's layout (and the trainers on
it), and bad input."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
av = pytest.importorskip("av")
import pyarrow.parquet as pq  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from test_data import small_dataset, write_calvin_fixture  # noqa: E402,F401  (150 frames of CALVIN play data, 4 windows)
from test_widowx_data import robot_split, video_split  # noqa: E402,F401  (3 demonstrations, 2 clips, 48 px)

from susie_bench.cli import main  # noqa: E402
from susie_bench.data.calvin_dataset import CalvinDataset  # noqa: E402
from susie_bench.data.lerobot import (  # noqa: E402
    LeRobotError,
    export_lerobot,
    import_lerobot,
    parse_map,
    v3,  # noqa: E402
)
from susie_bench.data.lerobot import features as F  # noqa: E402
from susie_bench.text_encoder import embed  # noqa: E402

# Mean absolute error of decoded frames against ours, in 8-bit levels (AV1, CRF 30, yuv420p: the
# loss is mostly the halved chroma resolution, so small images lose more). Measured: 2.1 / 2.4
# for CALVIN's 200 px static / 84 px gripper camera, 4.0 for the 48 px WidowX test images.
MAE_CALVIN = 3.0
MAE_48PX = 5.0
DOCTOR = shutil.which("lerobot-doctor")
FILES = {"meta/info.json", "meta/stats.json", "meta/tasks.parquet", "meta/susie_bench.json",
         "meta/episodes/chunk-000/file-000.parquet", "data/chunk-000/file-000.parquet"}


def _export(source: Path, out: Path) -> Path:
    assert main(["export-data", str(source), "--format", "lerobot", "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture(scope="module")
def calvin_export(small_dataset, tmp_path_factory) -> Path:  # noqa: F811
    return _export(small_dataset, tmp_path_factory.mktemp("lerobot") / "calvin")


@pytest.fixture(scope="module")
def robot_export(robot_split, tmp_path_factory) -> Path:  # noqa: F811
    return _export(robot_split, tmp_path_factory.mktemp("lerobot") / "bridge")


@pytest.fixture(scope="module")
def video_export(video_split, tmp_path_factory) -> Path:  # noqa: F811
    return _export(video_split, tmp_path_factory.mktemp("lerobot") / "video")


# -- reading an export back with pyarrow and PyAV alone -----------------------------------------
def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()}


def _read(root: Path) -> tuple[dict, dict[str, np.ndarray], list[dict], dict[int, str]]:
    info = json.loads((root / "meta/info.json").read_text())
    table = pq.read_table(root / "data/chunk-000/file-000.parquet")
    data = {name: v3.column_to_numpy(table.column(name)) for name in table.column_names}
    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    return info, data, episodes, v3.read_tasks(root / "meta/tasks.parquet")


def _decoded(root: Path, feature: str) -> tuple[np.ndarray, np.ndarray]:
    """Every frame of a camera's video and its time in seconds."""
    with av.open(str(root / f"videos/{feature}/chunk-000/file-000.mp4")) as container:
        frames = list(container.decode(video=0))
    return np.stack([f.to_ndarray(format="rgb24") for f in frames]), np.array([float(f.time) for f in frames])


def _check_export(root: Path, ds: CalvinDataset, kind: str, columns: dict[str, str], mae: float) -> dict:
    """The export at ``root`` holds exactly ``ds``'s language windows: ``columns`` maps each
    feature to our key. Returns the measured mean abs error per camera."""
    fps, robot_type, _ = F.KINDS[kind]
    info, data, episodes, tasks = _read(root)
    videos = [f for f in columns if f.startswith("observation.images.")]
    assert _files(root) == FILES | {f"videos/{f}/chunk-000/file-000.mp4" for f in videos}
    total = sum(a.end - a.start + 1 for a in ds.annotations)
    assert {k: info[k] for k in ("codebase_version", "robot_type", "fps", "total_episodes", "total_frames",
                                 "total_tasks", "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb",
                                 "splits", "data_path")} == {
        "codebase_version": "v3.0", "robot_type": robot_type, "fps": fps, "total_episodes": len(ds.annotations),
        "total_frames": total, "total_tasks": len({a.instruction for a in ds.annotations}), "chunks_size": 1000,
        "data_files_size_in_mb": 100, "video_files_size_in_mb": 200, "splits": {"train": f"0:{len(ds.annotations)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"}
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    assert list(info["features"]) == [*columns, "timestamp", "frame_index", "episode_index", "index", "task_index"]
    assert "action" in info["features"] if "action" in columns else "action" not in info["features"]
    first = ds.frame(ds.annotations[0].start, keys=list(columns.values()))
    for feature, key in columns.items():
        ft = info["features"][feature]
        if feature in videos:
            h, w = first[key].shape[:2]
            assert ft["shape"] == [h, w, 3] and ft["names"] == ["height", "width", "channels"]
            assert ft["info"] == {"video.height": h, "video.width": w, "video.codec": "av1", "video.pix_fmt": "yuv420p",
                                  "video.is_depth_map": False, "video.fps": fps, "video.channels": 3,
                                  "has_audio": False}
        else:
            assert ft["dtype"] == "float32" and ft["shape"] == [first[key].shape[0]]
            assert len(ft["names"]) == first[key].shape[0]
    assert info["features"]["timestamp"] == {"dtype": "float32", "shape": [1], "names": None}

    # frames: global index, per-episode frame_index and timestamp = frame_index / fps, tasks
    assert np.array_equal(data["index"], np.arange(total))
    decoded = {f: _decoded(root, f) for f in videos}
    errors = {f: [] for f in videos}
    stats = json.loads((root / "meta/stats.json").read_text())
    assert set(stats) == set(info["features"]) and set(stats["timestamp"]) == {
        "min", "max", "mean", "std", "count", *v3.QUANTILE_KEYS}
    for k, (ann, ep) in enumerate(zip(ds.annotations, episodes)):
        n = ann.end - ann.start + 1
        window = ds.window(k, keys=list(columns.values()))
        rows = np.flatnonzero(data["episode_index"] == k)
        start = int(rows[0])
        assert ep["episode_index"] == k and ep["tasks"] == [ann.instruction] and ep["length"] == n
        assert (ep["dataset_from_index"], ep["dataset_to_index"]) == (start, start + n)
        assert (ep["data/chunk_index"], ep["data/file_index"]) == (0, 0)
        assert ep["meta/episodes/chunk_index"] == ep["meta/episodes/file_index"] == 0
        assert np.array_equal(data["frame_index"][rows], np.arange(n))
        assert np.array_equal(data["timestamp"][rows], (np.arange(n) / fps).astype(np.float32))
        assert {tasks[int(t)] for t in data["task_index"][rows]} == {ann.instruction}
        for feature, key in columns.items():
            if feature in videos:
                frames, times = decoded[feature]
                assert ep[f"videos/{feature}/from_timestamp"] == pytest.approx(start / fps)
                assert ep[f"videos/{feature}/to_timestamp"] == pytest.approx((start + n) / fps)
                picked = [int(np.argmin(np.abs(times - (start + i) / fps))) for i in range(n)]
                assert np.allclose(times[picked], (start + np.arange(n)) / fps, atol=v3.TIMESTAMP_TOLERANCE_S)
                errors[feature].append(np.abs(frames[picked].astype(int) - window[key].astype(int)).mean())
                assert np.asarray(ep[f"stats/{feature}/mean"]).shape == (3, 1, 1)
                assert np.allclose(np.ravel(ep[f"stats/{feature}/mean"]),
                                   window[key].reshape(-1, 3).mean(0) / 255.0)
            else:  # states and actions exactly, as float32
                expected = window[key].astype(np.float32)
                if key == "scene_obs":  # our files list red, blue, pink already
                    assert ds.block_order(ann.start) == ("red", "blue", "pink")
                assert np.array_equal(data[feature][rows], expected), feature
                assert np.allclose(ep[f"stats/{feature}/min"], expected.min(0))
                assert np.allclose(ep[f"stats/{feature}/max"], expected.max(0))
                assert np.allclose(ep[f"stats/{feature}/mean"], expected.mean(0), atol=1e-6)
                assert ep[f"stats/{feature}/count"] == [n]
        assert ep["stats/index/min"] == [start] and ep["stats/index/max"] == [start + n - 1]
    for feature, key in columns.items():
        if feature not in videos:
            assert np.allclose(stats[feature]["min"], data[feature].min(0))
            assert np.allclose(stats[feature]["max"], data[feature].max(0))
            assert np.allclose(stats[feature]["mean"], data[feature].astype(np.float64).mean(0), atol=1e-6)
            assert np.allclose(stats[feature]["std"], data[feature].astype(np.float64).std(0), atol=1e-6)
            assert stats[feature]["count"] == [total]
    for feature in videos:
        assert len(decoded[feature][0]) == total
    measured = {f: float(np.mean(e)) for f, e in errors.items()}
    assert all(max(e) < mae for e in errors.values()), measured
    sidecar = json.loads((root / "meta/susie_bench.json").read_text())
    assert sidecar["source"]["fingerprint"] == ds.fingerprint() and sidecar["source"]["kind"] == kind
    assert sidecar["keys"] == columns
    assert [(e["source_start"], e["source_end"], e["task"]) for e in sidecar["episodes"]] == [
        (a.start, a.end, a.task) for a in ds.annotations]
    return measured


def test_calvin_export(small_dataset, calvin_export):  # noqa: F811
    ds = CalvinDataset(small_dataset, "training")
    columns = {"observation.images.static": "rgb_static", "observation.images.gripper": "rgb_gripper",
               "observation.state": "robot_obs", "observation.environment_state": "scene_obs",
               "action": "rel_actions", "absolute_action": "actions"}
    measured = _check_export(calvin_export, ds, "calvin", columns, MAE_CALVIN)
    print(f"CALVIN round-trip mean abs error: {measured}")
    info = json.loads((calvin_export / "meta/info.json").read_text())
    assert info["features"]["observation.state"]["names"][:3] == ["tcp_x", "tcp_y", "tcp_z"]
    assert info["features"]["action"]["names"] == ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"]
    assert info["features"]["observation.environment_state"]["names"][6] == "red_block_x"


def test_bridge_demonstrations_export(robot_split, robot_export):  # noqa: F811
    ds = CalvinDataset(robot_split, "training")
    columns = {"observation.images.static": "rgb_static", "observation.state": "robot_obs", "action": "actions"}
    print(f"WidowX 48 px round-trip mean abs error: {_check_export(robot_export, ds, 'bridge', columns, MAE_48PX)}")


def test_video_clips_export_has_no_action(video_split, video_export):  # noqa: F811
    ds = CalvinDataset(video_split, "training")
    _check_export(video_export, ds, "video", {"observation.images.static": "rgb_static"}, MAE_48PX)
    sidecar = json.loads((video_export / "meta/susie_bench.json").read_text())
    assert sidecar["export"]["has_actions"] is False


def test_export_is_deterministic(small_dataset, calvin_export, tmp_path):  # noqa: F811
    again = export_lerobot(small_dataset, tmp_path / "again", progress=False)
    assert _files(again) == _files(calvin_export)
    differing = [name for name in sorted(_files(again))
                 if (again / name).read_bytes() != (calvin_export / name).read_bytes()]
    assert not differing  # parquet, JSON and (libsvtav1 is deterministic here) mp4


def test_calvins_own_files_export_with_our_block_order(tmp_path):
    """CALVIN's own files (no collection.json; scene A lists its blocks pink, blue, red): the
    export's environment_state is in the order its names say, red, blue, pink."""
    write_calvin_fixture(tmp_path / "calvin")
    ds = CalvinDataset(tmp_path / "calvin", "training")
    out = export_lerobot(tmp_path / "calvin", tmp_path / "out", progress=False)
    info, data, episodes, _ = _read(out)
    assert info["robot_type"] == "franka" and info["total_episodes"] == len(ds.annotations) == 2
    scene = ds.window(0, ("scene_obs",))["scene_obs"].astype(np.float32)
    assert ds.block_order(ds.annotations[0].start) == ("pink", "blue", "red")
    rows = data["observation.environment_state"][data["episode_index"] == 0]
    assert np.array_equal(rows[:, :6], scene[:, :6])
    assert np.array_equal(rows[:, 6:12], scene[:, 18:24])  # red
    assert np.array_equal(rows[:, 12:18], scene[:, 12:18])  # blue
    assert np.array_equal(rows[:, 18:24], scene[:, 6:12])  # pink
    assert json.loads((out / "meta/susie_bench.json").read_text())["source"]["collection"] is None


def test_image_stats_are_numpys():
    rng = np.random.default_rng(1)
    images = rng.integers(0, 256, (7, 9, 11, 3), dtype=np.uint8)
    images[..., 1] //= 3
    stats = v3.image_stats(images)
    flat = images.reshape(-1, 3).astype(np.float64)
    for key, expected in [("min", flat.min(0)), ("max", flat.max(0)), ("mean", flat.mean(0)), ("std", flat.std(0)),
                          *zip(v3.QUANTILE_KEYS, np.quantile(flat, v3.QUANTILES, axis=0))]:
        assert stats[key].shape == (3, 1, 1) and np.allclose(stats[key].ravel(), expected / 255.0), key
    assert stats["count"].tolist() == [7]


def test_tasks_parquet_is_pandas_shaped(calvin_export):
    """LeRobot reads tasks.parquet with pandas: the task strings are the frame's index."""
    table = pq.read_table(calvin_export / "meta/tasks.parquet")
    assert table.column_names == ["task_index", "__index_level_0__"]
    assert json.loads(table.schema.metadata[b"pandas"])["index_columns"] == ["__index_level_0__"]
    assert table.column("task_index").to_pylist() == list(range(table.num_rows))


# -- lerobot-doctor ---------------------------------------------------------------------------
def _doctor(root: Path, *extra: str) -> tuple[int, dict, str]:
    if DOCTOR is None:
        pytest.skip("lerobot-doctor is not installed (pip install 'susie_bench[test]')")
    done = subprocess.run([DOCTOR, str(root), "--ci", *extra], capture_output=True, text=True, timeout=120)
    return done.returncode, json.loads(done.stdout), done.stderr.strip().splitlines()[-1]


@pytest.mark.parametrize("which", ["calvin_export", "robot_export"])
def test_lerobot_doctor_ci_passes(which, request):
    code, report, summary = _doctor(request.getfixturevalue(which))
    failed = {c["name"]: [m["message"] for m in c["messages"] if m["severity"] == "FAIL"]
              for c in report["checks"] if c["severity"] == "FAIL"}
    assert code == 0 and not failed, (summary, failed)
    assert summary.startswith("lerobot-doctor: ") and summary.endswith(" 0 fail"), summary
    print(f"{which}: {summary}")


def test_lerobot_doctor_on_clips_fails_only_for_having_no_actions(video_export):
    """Clips have no actions by nature: the doctor's Training Readiness check fails them ("No
    action features found -- cannot train any policy"); every other check passes its gate."""
    code, report, summary = _doctor(video_export)
    failed = {c["name"]: [m["message"] for m in c["messages"] if m["severity"] == "FAIL"]
              for c in report["checks"] if c["severity"] == "FAIL"}
    assert code == 1 and failed == {"Training Readiness": ["No action features found -- cannot train any policy"]}
    others = "metadata,temporal,actions,videos,statistics,episodes,consistency,anomalies,portability,per_episode"
    code, _, summary = _doctor(video_export, "--checks", others)
    assert code == 0 and summary.endswith(" 0 fail"), summary


# -- import back into CALVIN's layout ------------------------------------------------------------
def test_import_round_trip_calvin(small_dataset, calvin_export, tmp_path, capsys):  # noqa: F811
    assert main(["import-data", str(calvin_export), "--out", str(tmp_path / "back"), "--no-progress"]) == 0
    assert "4 recordings, 4 language windows" in capsys.readouterr().out
    ours, back = CalvinDataset(small_dataset, "training"), CalvinDataset(tmp_path / "back", "training")
    assert [(a.task, a.instruction) for a in back.annotations] == [(a.task, a.instruction) for a in ours.annotations]
    assert back.episodes == [(b.start, b.end) for b in back.annotations]  # one recording per window
    assert np.array_equal(np.stack([a.embedding for a in back.annotations]),
                          embed([a.instruction for a in ours.annotations]))
    assert back.manifest["format"] == "calvin" and back.manifest["complete"]
    for k in range(len(ours.annotations)):
        mine, theirs = ours.window(k), back.window(k)  # every key CALVIN's frames have
        for key in ("actions", "rel_actions", "robot_obs", "scene_obs"):
            assert np.array_equal(theirs[key], mine[key].astype(np.float32)), key
        for key in ("rgb_static", "rgb_gripper"):
            assert theirs[key].shape == mine[key].shape and theirs[key].dtype == np.uint8
            assert np.abs(theirs[key].astype(int) - mine[key].astype(int)).mean() < MAE_CALVIN
    from susie_bench.data.torch_dataset import CalvinTrainingDataset

    samples = CalvinTrainingDataset(tmp_path / "back", goal_range=(0, 5))
    sample = samples[(0, 7)]
    assert len(samples) == len(back) and sample["actions"].shape == (4, 7) and sample["robot_obs"].shape == (15,)
    assert sample["has_language"] and sample["instruction"] == ours.annotations[0].instruction
    assert len(CalvinTrainingDataset(tmp_path / "back", labelled_only=True, goal_range=(20, 21))) == len(back)


def test_import_round_trip_widowx(robot_split, robot_export, video_export, tmp_path):  # noqa: F811
    from susie_bench.data.bridge_dataset import bridge_dataset, split_kind

    robot = import_lerobot(robot_export, tmp_path / "robot", progress=False).parent
    video = import_lerobot(video_export, tmp_path / "video", progress=False).parent
    assert (split_kind(robot), split_kind(video)) == ("robot", "video")
    ours, back = CalvinDataset(robot_split, "training"), CalvinDataset(robot, "training")
    assert [(a.task, a.instruction) for a in back.annotations] == [(a.task, a.instruction) for a in ours.annotations]
    for k in range(len(ours.annotations)):
        assert np.array_equal(back.window(k, ("actions",))["actions"], ours.window(k, ("actions",))["actions"])
    assert bridge_dataset(robot)[(0, 1)]["actions"].shape == (4, 7)
    assert not bridge_dataset(video)[(0, 1)]["has_actions"]


def test_import_map_leaves_out_and_renames(calvin_export, tmp_path):
    split = import_lerobot(calvin_export, tmp_path / "static_only", mapping=parse_map(["observation.images.gripper="]),
                           progress=False)
    assert np.load(next(split.glob("episode_*.npz"))).files == [
        "actions", "rel_actions", "robot_obs", "scene_obs", "rgb_static"]
    # A dataset that is not our export (no sidecar) with another name for the static camera
    foreign = tmp_path / "foreign"
    shutil.copytree(calvin_export, foreign)
    (foreign / "meta/susie_bench.json").unlink()
    info = json.loads((foreign / "meta/info.json").read_text())
    info["features"] = {("observation.images.top" if k == "observation.images.static" else k): v
                        for k, v in info["features"].items()}
    (foreign / "meta/info.json").write_text(json.dumps(info, indent=4))
    (foreign / "videos/observation.images.static").rename(foreign / "videos/observation.images.top")
    path = foreign / "meta/episodes/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    pq.write_table(table.rename_columns([c.replace("observation.images.static", "observation.images.top")
                                         for c in table.column_names]), path)
    with pytest.raises(LeRobotError, match=r"no observation.images.static feature.*--map FEATURE=rgb_static"):
        import_lerobot(foreign, tmp_path / "fails", progress=False)
    assert not (tmp_path / "fails").exists()
    split = import_lerobot(foreign, tmp_path / "mapped", mapping=parse_map(["observation.images.top=rgb_static"]),
                           progress=False)
    back = CalvinDataset(split.parent, "training")
    assert back.manifest["config"]["map"]["observation.images.top"] == "rgb_static"
    assert back.annotations[0].task == "turn_off_led"  # from the bundled sentence, without our sidecar


def test_bad_input_is_refused(small_dataset, calvin_export, tmp_path, capsys):  # noqa: F811
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "x").write_text("")
    assert main(["export-data", str(small_dataset), "--out", str(busy)]) == 2
    assert main(["import-data", str(calvin_export), "--out", str(busy)]) == 2
    assert capsys.readouterr().err.count("is not empty") == 2
    assert main(["import-data", str(small_dataset), "--out", str(tmp_path / "a")]) == 2
    assert "not a LeRobot dataset" in capsys.readouterr().err
    with pytest.raises(LeRobotError, match="FEATURE=KEY"):
        parse_map(["observation.state"])
    with pytest.raises(LeRobotError, match="not one of our keys"):
        parse_map(["observation.state=state"])
    with pytest.raises(LeRobotError, match=r"no features \['observation.images.wrist'\]"):
        import_lerobot(calvin_export, tmp_path / "b", mapping={"observation.images.wrist": "rgb_gripper"})
    # a LeRobot v2.1 dataset
    old = tmp_path / "v21"
    (old / "meta").mkdir(parents=True)
    (old / "meta/info.json").write_text(json.dumps({"codebase_version": "v2.1", "fps": 30, "features": {}}))
    (old / "meta/episodes.jsonl").write_text('{"episode_index": 0, "tasks": ["x"], "length": 2}\n')
    with pytest.raises(LeRobotError,
                       match=r"codebase_version 'v2.1'; import-data reads v3.0.*convert_dataset_v21_to_v30"):
        import_lerobot(old, tmp_path / "c")
    with pytest.raises(LeRobotError, match="unknown video codec"):
        export_lerobot(small_dataset, tmp_path / "d", video_codec="mjpeg")
    assert not any(p.name.endswith(".tmp") for p in tmp_path.iterdir())
