"""Bridge-like robot trajectories and video-only clips, written in CALVIN's dataset calvin_format.

Two collections, one machinery (``susie-bench collect --env bridge-like`` and ``--env video``):

* ``robot`` (:class:`BridgeConfig` with ``kind="robot"``): BridgeData V2's kind of data. Each
  *trajectory* is one scripted demonstration in one of the bridge-like training scenes
  (:mod:`susie_bench.envs.widowx.training_scenes`): a fresh random placement, one task drawn from the
  feasible ones (:mod:`susie_bench.tasks.widowx.bridge`), one instruction in BridgeData's style, the
  WidowX expert (with natural variation) acting at 5 Hz until the task's success test fires.
  Only successful demonstrations are kept (a failed attempt is drawn again from the next
  attempt's seeds), as BridgeData keeps its demonstrations.
* ``video`` (``kind="video"``): the stand-in for Something-Something V2's human videos. Each
  *clip* shows a free-floating hand (:mod:`susie_bench.envs.widowx.hand`) moving things on a
  table, scene B's and C's novel objects among them, with a caption and no actions.

Layout (CALVIN's, :mod:`susie_bench.data.calvin_format`, read by
:class:`~susie_bench.data.calvin_dataset.CalvinDataset` and
:class:`~susie_bench.data.torch_dataset.CalvinTrainingDataset`):

    <root>/<split>/episode_0000123.npz   one frame per file
    <root>/<split>/ep_start_end_ids.npy  [first, last] frame of each trajectory or clip
    <root>/<split>/lang_annotations/auto_lang_ann.npy  one window per trajectory: all its
                                         frames, its instruction (caption), the task family
    <root>/<split>/collection.json       config, every finished trajectory's record, "complete"

Trajectory (or clip) ``k`` owns the frame ids ``k * stride .. k * stride + length - 1`` with
``stride = max_steps + 1``, so ids are fixed in advance whatever order trajectories finish in.
A robot frame holds ``rgb_static`` (uint8, ``image_size`` square), ``robot_obs`` (14) and
``scene_obs`` (7 per object of its scene, in the scene's order) before the step, and
``actions``: the 7-d BridgeData action applied at that step (float32, exactly as given to
the env, so it replays bit for bit), the last frame being the observation after the last
action, with a no-op action (zero motion, the gripper held). A video frame holds only
``rgb_static``. Each trajectory's record in ``collection.json`` has its scene, task,
instruction, placement, attempt and seeds: resetting the scene to that placement
(``reset(options={"layout": ...})``) and stepping the recorded actions reproduces every
recorded observation exactly.

Reproducibility and crash safety as CALVIN's collector: a trajectory depends only on
``SeedSequence([seed, kind code, split code, k, attempt])``; frames are written atomically,
the manifest (fsynced) and the index files, which cover the finished prefix, are rewritten at
most every ``SAVE_EVERY_S`` and when the collection stops, ``"complete": true`` comes last.
Any number of workers, and a resume after a kill, give the same bytes.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import signal
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from susie_bench.collection.calvin import CollectionError, OutputDirError
from susie_bench.data import calvin_format
from susie_bench.data.calvin_dataset import CalvinDataset
from susie_bench.data.calvin_format import write_manifest
from susie_bench.envs.physics import PhysicsError
from susie_bench.envs.widowx.env import WidowXEnv
from susie_bench.experts.widowx.expert import WidowXExpert
from susie_bench.tasks.widowx import bridge
from susie_bench.tasks.widowx.bridge import FAMILIES
from susie_bench.text_encoder import embed
from susie_bench.processes import queued_jobs, stream_job_messages

MANIFEST_VERSION = 1
KINDS = ("robot", "video")
KIND_CODES = {"robot": 2, "video": 3}  # CALVIN's collector uses no kind code: its seeds never meet these
SPLIT_CODES = {"training": 0, "validation": 1}
DEFAULT_TRAJECTORIES = 20
DEFAULT_CLIPS = 20
DEFAULT_MAX_STEPS = 120  # 24 s at 5 Hz, as a WidowX trial
DEFAULT_VIDEO_STEPS = 40  # 8 s
DEFAULT_ATTEMPTS = 10
SAVE_EVERY_S = 10.0  # the manifest and index files, while a collection runs


@dataclass(frozen=True)
class BridgeConfig:
    """Everything that decides a split's bytes (``workers`` and progress do not)."""

    kind: str = "robot"
    split: str = "training"
    count: int = DEFAULT_TRAJECTORIES  # trajectories (robot) or clips (video)
    seed: int = 0
    scenes: int = 16  # robot: the training scenes bridge-0 .. bridge-(scenes - 1)
    image_size: int = 256
    max_steps: int = DEFAULT_MAX_STEPS  # per trajectory (its frames: at most max_steps + 1)
    attempts: int = DEFAULT_ATTEMPTS  # draws per trajectory before the collection gives up
    variation: bool = True
    compress: bool = False  # zlib-compressed frames, about 2.7x smaller (calvin_format.save_frame)
    families: tuple[str, ...] = ("put_on", "put_in", "move")

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown collection kind {self.kind!r}; expected one of {KINDS}")
        if self.split not in SPLIT_CODES:
            raise ValueError(f"unknown split {self.split!r}; expected one of {tuple(SPLIT_CODES)}")
        for name in ("count", "scenes", "attempts"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not isinstance(self.max_steps, int) or self.max_steps < 2:
            raise ValueError(f"max_steps must be an integer >= 2, got {self.max_steps!r}")
        if not isinstance(self.image_size, int) or not 16 <= self.image_size <= 1024:
            raise ValueError(f"image_size must be an integer from 16 to 1024 pixels, got {self.image_size!r}")
        unknown = [f for f in self.families if f not in FAMILIES]
        if unknown or not self.families:
            raise ValueError(f"families must be some of {FAMILIES}, got {list(self.families)}")
        if self.count * self.stride >= 10 ** 7:
            raise ValueError(f"{self.count} x {self.stride} frame ids overflow the layout's 7-digit file names")

    @property
    def stride(self) -> int:
        """Frame ids per trajectory: trajectory k's frames start at k * stride."""
        return self.max_steps + 1

    def to_json(self) -> dict[str, Any]:
        return json.loads(json.dumps(asdict(self)))


def seeds(config: BridgeConfig, index: int, attempt: int) -> np.random.SeedSequence:
    return np.random.SeedSequence([config.seed, KIND_CODES[config.kind], SPLIT_CODES[config.split], index, attempt])


# -- one robot trajectory ----------------------------------------------------------------------
class TrajectoryFailed(Exception):
    """The expert did not finish the drawn task (or no task was feasible): draw again."""


def record_robot(env_for: Callable[[str], Any], config: BridgeConfig, index: int, attempt: int) -> tuple[list[dict[str, np.ndarray]], dict[str, Any]]:
    """One attempt at trajectory ``index``: its frames and record, or TrajectoryFailed."""
    scene_seq, layout_seq, task_seq, agent_seq = seeds(config, index, attempt).spawn(4)
    scene_rng, layout_rng, task_rng = (np.random.default_rng(seq) for seq in (scene_seq, layout_seq, task_seq))
    scene = f"bridge-{int(scene_rng.integers(config.scenes))}"
    env = env_for(scene)
    placement_ = env.scene.sample(env.scene, layout_rng) if env.scene.sample else None
    start = {name: [float(v) for v in p] for name, p in placement_.items()}
    obs, info = env.reset(options={"layout": start})
    picked = bridge.sample_task(env.scene, info, task_rng, config.families)
    if picked is None:
        raise TrajectoryFailed("no feasible task")
    task, instruction = picked
    agent_seed = int(agent_seq.generate_state(1)[0])
    expert = WidowXExpert(seed=agent_seed, variation=config.variation)
    expert.attach(env)
    expert.reset_task(task)
    start_info, frames = info, []
    for step in range(config.max_steps):
        action = np.asarray(expert.act(obs), dtype=np.float32)
        frames.append(_robot_frame(obs, action))
        obs, _, _, _, info = env.step(action)
        if task.success(start_info, info):
            break
    else:
        raise TrajectoryFailed(f"{task.name} not done in {config.max_steps} steps ({expert.failure or 'timeout'})")
    held = np.array([0, 0, 0, 0, 0, 0, action[6]], dtype=np.float32)
    frames.append(_robot_frame(obs, held))
    record = {"scene": scene, "task": task.name, "family": task.family, "instruction": instruction,
              "layout": start, "attempt": attempt, "agent_seed": agent_seed, "steps": len(frames) - 1}
    return frames, record


def _robot_frame(obs: dict[str, np.ndarray], action: np.ndarray) -> dict[str, np.ndarray]:
    return {"rgb_static": obs["rgb_static"], "robot_obs": obs["robot_obs"], "scene_obs": obs["scene_obs"],
            "actions": action}


# -- jobs, in this process or in workers -------------------------------------------------------
class _Recorder:
    """Records trajectories (or clips) of one config in this process, envs cached per scene."""

    def __init__(self, config: BridgeConfig, split_dir: Path, max_envs: int = 8):
        self.config, self.split_dir, self.max_envs = config, split_dir, max_envs
        self._envs: dict[str, Any] = {}

    def env_for(self, scene: str) -> Any:
        if scene not in self._envs:
            if len(self._envs) >= self.max_envs:  # the least recently made goes (each holds a GL context)
                self._envs.pop(next(iter(self._envs))).close()
            self._envs[scene] = WidowXEnv(scene, obs_mode="rgb", image_size=self.config.image_size)
        return self._envs[scene]

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()

    def record(self, index: int) -> dict[str, Any]:
        """Record trajectory ``index`` (drawing again after a failed attempt), write its frames,
        return its manifest record."""
        config = self.config
        reasons = []
        for attempt in range(config.attempts):
            try:
                if config.kind == "robot":
                    frames, record = record_robot(self.env_for, config, index, attempt)
                else:
                    from susie_bench.envs.widowx.hand import record_clip

                    frames, record = record_clip(config, index, attempt, seeds(config, index, attempt))
            except (TrajectoryFailed, PhysicsError, RuntimeError) as error:
                reasons.append(f"attempt {attempt}: {type(error).__name__}: {error}")
                continue
            start = index * config.stride
            for offset, arrays in enumerate(frames):
                calvin_format.save_frame(calvin_format.frame_path(self.split_dir, start + offset), arrays, compress=config.compress)
            return {"index": index, "start": start, "end": start + len(frames) - 1, **record}
        raise CollectionError(f"trajectory {index}: no success in {config.attempts} attempts:\n" + "\n".join(reasons))


def _here(indices: Sequence[int], config: BridgeConfig, split_dir: Path) -> Iterator[dict[str, Any]]:
    recorder = _Recorder(config, split_dir)
    try:
        for index in indices:
            yield recorder.record(index)
    finally:
        recorder.close()


def _worker_main(config: BridgeConfig, split_dir: Path, jobs: mp.Queue, results: mp.Queue) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends workers
    try:
        for record in _here(queued_jobs(jobs), config, split_dir):
            results.put(("record", record))
        results.put(("done", None))
    except BaseException:  # noqa: BLE001 - the parent gets the traceback and raises
        results.put(("crash", traceback.format_exc()))


def _in_workers(indices: Sequence[int], config: BridgeConfig, split_dir: Path, workers: int) -> Iterator[dict]:
    for _, record in stream_job_messages(_worker_main, (config, split_dir), indices, workers, "susie-bench-bridge",
                                         CollectionError):
        yield record


# -- the split directory -----------------------------------------------------------------------
@dataclass
class Manifest:
    config: dict[str, Any]
    records: dict[str, dict[str, Any]] = field(default_factory=dict)  # "0000012" -> record
    complete: bool = False

    def to_json(self) -> dict[str, Any]:
        kind = self.config["kind"]
        return {"format": "bridge" if kind == "robot" else "video", "version": MANIFEST_VERSION,
                "actions": kind == "robot", "complete": self.complete, "config": self.config,
                "frames_done": sum(r["end"] - r["start"] + 1 for r in self.records.values()),
                "trajectories": self.records}


def _open_split(split_dir: Path, config: BridgeConfig, resume: bool) -> Manifest:
    path = split_dir / calvin_format.MANIFEST_FILE
    if resume and path.exists():
        stored = json.loads(path.read_text())
        if stored.get("version") != MANIFEST_VERSION or stored.get("config") != config.to_json():
            raise OutputDirError(f"cannot resume {split_dir}: it was collected with different settings "
                                 f"({stored.get('config')}); use the original settings or a new --out")
        for tmp in split_dir.rglob("*.tmp"):  # a kill can leave a temporary file behind
            tmp.unlink()
        return Manifest(stored["config"], stored["trajectories"], stored["complete"])
    if split_dir.exists() and any(split_dir.iterdir()):
        raise OutputDirError(f"{split_dir} is not empty; pass --resume to continue it, or choose a new --out")
    split_dir.mkdir(parents=True, exist_ok=True)
    manifest = Manifest(config.to_json())
    write_manifest(split_dir, manifest)
    return manifest


def _done_prefix(count: int, manifest: Manifest) -> list[dict[str, Any]]:
    records = []
    for index in range(count):
        record = manifest.records.get(f"{index:07d}")
        if record is None:
            break
        records.append(record)
    return records


def write_index_files(split_dir: Path, records: Sequence[dict[str, Any]],
                      embed_fn: Callable[[list[str]], np.ndarray]) -> None:
    """ep_start_end_ids.npy and the language annotations (one window per trajectory) of
    ``records`` (the finished prefix, in order)."""
    ep_start_end = np.array([[r["start"], r["end"]] for r in records], dtype=np.int64).reshape(-1, 2)
    sentences = [r["instruction"] for r in records]
    embeddings = embed_fn(sentences) if sentences else np.zeros((0, 384), np.float32)
    lang = calvin_format.language_annotations([(r["start"], r["end"]) for r in records], sentences,
                                       [r["family"] for r in records], embeddings)
    # language first and the episode list last, as CALVIN's collector does
    calvin_format.save_npy(split_dir / calvin_format.LANG_DIR / calvin_format.LANG_FILE, lang)
    calvin_format.save_npy(split_dir / calvin_format.EP_START_END_FILE, ep_start_end)


def collect(root: str | os.PathLike, config: BridgeConfig, *, workers: int | None = None, resume: bool = False,
            progress: bool = True, embed_fn: Callable[[list[str]], np.ndarray] | None = None) -> Path:
    """Collect (or finish collecting) ``<root>/<config.split>``; returns the split directory.
    ``workers`` processes record trajectories (default 1); the bytes do not depend on it."""
    from tqdm import tqdm

    embed_fn = embed_fn or embed
    split_dir = Path(root) / config.split
    manifest = _open_split(split_dir, config, resume)
    todo = [index for index in range(config.count) if f"{index:07d}" not in manifest.records]
    unit = "trajectory" if config.kind == "robot" else "clip"
    bar = tqdm(total=config.count, initial=config.count - len(todo), unit=unit, disable=not progress,
               desc=f"{config.kind} {config.split}", dynamic_ncols=True)
    try:
        source = _here(todo, config, split_dir) if (workers or 1) == 1 else _in_workers(todo, config, split_dir,
                                                                                         workers)
        prefix, saved = len(_done_prefix(config.count, manifest)), -math.inf
        for record in source:
            manifest.records[f"{record['index']:07d}"] = record
            bar.update(1)
            # The manifest and index files are rewritten whole, so each write costs more the
            # longer the collection: at most every SAVE_EVERY_S (a kill redoes what finished
            # since, the same bytes again), else the bookkeeping of thousands grows quadratic.
            if time.monotonic() - saved < SAVE_EVERY_S:
                continue
            saved = time.monotonic()
            write_manifest(split_dir, manifest)
            done = _done_prefix(config.count, manifest)
            if len(done) != prefix:
                prefix = len(done)
                write_index_files(split_dir, done, embed_fn)
    except BaseException:
        write_manifest(split_dir, manifest)  # what finished since the last save (a SIGKILL loses it)
        raise
    finally:
        bar.close()
    write_index_files(split_dir, _done_prefix(config.count, manifest), embed_fn)
    manifest.complete = True
    write_manifest(split_dir, manifest)
    return split_dir


def replay(split_dir: str | os.PathLike, index: int) -> tuple[list[dict[str, np.ndarray]], list[dict[str, np.ndarray]]]:
    """Trajectory ``index`` of a robot split as recorded and as replayed (its scene reset to the
    recorded placement, the recorded actions stepped): two lists of {robot_obs, scene_obs}."""
    split_dir = Path(split_dir)
    ds = CalvinDataset(split_dir.parent, split_dir.name)
    record = ds.manifest["trajectories"][f"{index:07d}"]
    recorded = ds.frames(range(record["start"], record["end"] + 1), keys=("robot_obs", "scene_obs", "actions"))
    env = WidowXEnv(record["scene"], obs_mode="state")
    try:
        obs, _ = env.reset(options={"layout": record["layout"]})
        replayed = [{"robot_obs": obs["robot_obs"], "scene_obs": obs["scene_obs"]}]
        for action in recorded["actions"][:-1]:
            obs, _, _, _, _ = env.step(action)
            replayed.append({"robot_obs": obs["robot_obs"], "scene_obs": obs["scene_obs"]})
    finally:
        env.close()
    as_recorded = [{"robot_obs": r, "scene_obs": s} for r, s in zip(recorded["robot_obs"], recorded["scene_obs"])]
    return as_recorded, replayed
