"""Play data from the scripted expert, written in CALVIN's dataset calvin_format.

An *episode* is one long contiguous recording (``episode_len`` frames) in one scene: the expert
does random feasible tasks one after another, each named by a random training paraphrase,
until the task's success test fires, its step budget runs out, or the expert gives up. Each
completed task gives a candidate language window (at most ``window`` frames, from the task's
start to its success frame); a seeded subset of the split's windows is labelled so that about
``coverage`` (35%) of the frames lie in some window, as in CALVIN (fewer if the expert
completes too few tasks).

Reproducibility: everything an episode does is drawn from ``SeedSequence([seed, split,
episode])`` and its frame indices are fixed in advance, so episodes can be collected in any
order, in any number of processes, and after a resume, with the same bytes on disk.

Exact replay: every episode starts with ``env.reset(options={"robot_obs", "scene_obs"})`` on the
state stored in its first frame, and ``rel_actions[t]`` is exactly the (clipped, gripper
binarised) action applied at ``t``; resetting to the first frame and stepping the recorded
``rel_actions`` reproduces the recording bit for bit.

Crash safety: frames are written atomically; ``collection.json`` (the manifest, fsynced)
records each finished episode; the index files are rewritten atomically for the contiguous
prefix of finished episodes; ``"complete": true`` only once every episode is in.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import signal
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from importlib import import_module
from pathlib import Path
from typing import Any

import numpy as np

from susie_bench.data import calvin_format
from susie_bench.data.images import resize_rgb
from susie_bench.envs import calvin_env_id
from susie_bench.envs.calvin import geometry
from susie_bench.envs.calvin.env import CalvinEnv
from susie_bench.envs.physics import PhysicsError
from susie_bench.processes import queued_jobs, stream_job_messages
from susie_bench.ray_cluster import RayTaskFailed, connected, import_ray, run_batches
from susie_bench.tasks.calvin import TASKS_BY_NAME, get_task, instructions
from susie_bench.text_encoder import embed
from susie_bench.tasks.calvin.chains import initial_states
from susie_bench.tasks.calvin.start import initial_obs

MANIFEST_VERSION = 2  # 2: weighted task choice, task-balanced labels, image sizes
SPLIT_CODES = {"training": 0, "validation": 1}  # seeds of the two splits never coincide
DEFAULT_EPISODE_LEN = 1000
DEFAULT_TASK_STEPS = 360  # CALVIN's per-instruction budget
DEFAULT_COVERAGE = 0.35
DEFAULT_WINDOW = 64
# Collections record their expert's module by the name the CALVIN expert had when the format
# began, so their settings and fingerprints stay the same; it resolves to where it lives now.
DEFAULT_EXPERT = "susie_bench.agents.scripted"
EXPERT_MODULES = {DEFAULT_EXPERT: "susie_bench.experts.calvin"}
MAX_ATTEMPTS = 5  # recordings of one episode before a physics blow-up ends the collection
LATER_SETTINGS = {"shelf_starts": 0.0, "favour": []}
FAVOUR_WEIGHT = 8.0  # how much more often a favoured task is picked when feasible
PROGRESS_EVERY = 25  # frames between progress messages from a worker


class CollectionError(RuntimeError):
    """A collection did not finish (a worker failed): fix the cause and resume."""


class OutputDirError(CollectionError):
    """The output directory cannot be used as asked (not empty, or other settings)."""


@dataclass(frozen=True)
class CollectConfig:
    """Everything that decides a split's bytes (``workers`` and progress do not)."""

    split: str
    parts: tuple[tuple[str, int], ...]  # (scene letter, frames) in recording order
    seed: int = 0
    episode_len: int = DEFAULT_EPISODE_LEN
    first_index: int = 0  # global index of the split's first frame
    depth: bool = False
    variation: bool = True
    task_steps: int = DEFAULT_TASK_STEPS
    coverage: float = DEFAULT_COVERAGE
    window: int = DEFAULT_WINDOW
    expert: str = DEFAULT_EXPERT  # module with ScriptedAgent and feasible_tasks
    # Stored image sides (None: the camera's, 200 and 84 px). Models that train on smaller
    # images can be collected at their size (see data.images.resize_rgb) to save disk.
    static_size: int | None = None
    gripper_size: int | None = None
    compress: bool = False  # zlib-compressed npz entries (about 2.6x smaller)
    # Share of recordings that start from one of CALVIN's 192 evaluation start states (one or
    # two blocks on the sliding-door shelf) instead of every block on the table: the shelf
    # lifts are otherwise among the rarest completions.
    shelf_starts: float = 0.0
    # Tasks picked FAVOUR_WEIGHT times as often as task_weight says, when feasible: a
    # supplement's lever for the tasks a collection has too few windows of.
    favour: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.split not in calvin_format.SPLITS:
            raise ValueError(f"unknown split {self.split!r}; expected one of {calvin_format.SPLITS}")
        for scene, frames in self.parts:
            if scene not in calvin_format.SCENE_NAMES:
                raise ValueError(f"unknown CALVIN scene {scene!r}; expected one of {sorted(calvin_format.SCENE_NAMES)}")
            if frames < 1:
                raise ValueError(f"scene {scene}: frames must be >= 1, got {frames}")
        if self.episode_len < 2 or self.task_steps < 1 or self.window < 1:
            raise ValueError("episode_len must be >= 2, task_steps and window >= 1")
        for name in ("coverage", "shelf_starts"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if self.depth and (self.static_size or self.gripper_size):
            raise ValueError("depth is recorded at the camera's size: drop static_size/gripper_size or depth")
        for name in ("static_size", "gripper_size"):
            if getattr(self, name) is not None and getattr(self, name) < 8:
                raise ValueError(f"{name} must be at least 8 pixels, got {getattr(self, name)}")
        object.__setattr__(self, "favour", tuple(get_task(task).name for task in self.favour))  # unknown: ValueError

    @property
    def frames(self) -> int:
        return sum(frames for _, frames in self.parts)

    def to_json(self) -> dict[str, Any]:
        settings = json.loads(json.dumps(asdict(self)))
        # Settings added after the format's version 2 appear only where they are not at their
        # default, so earlier collections keep their manifests and fingerprints.
        for name, default in LATER_SETTINGS.items():
            if settings[name] == default:
                del settings[name]
        return settings


@dataclass(frozen=True)
class EpisodeJob:
    episode: int  # index within the split: seeds and the manifest key
    scene: str
    start: int  # global index of the first frame
    length: int


def plan_episodes(config: CollectConfig) -> list[EpisodeJob]:
    """The split's episodes: each part cut into ``episode_len`` pieces (the last one shorter),
    frame indices contiguous from ``first_index``."""
    jobs, start = [], config.first_index
    for scene, frames in config.parts:
        for k in range(math.ceil(frames / config.episode_len)):
            length = min(config.episode_len, frames - k * config.episode_len)
            jobs.append(EpisodeJob(len(jobs), scene, start, length))
            start += length
    return jobs


def parse_scene(env: str) -> str:
    """``"calvin-A"``, ``"A"`` or ``"susie_bench/CalvinA-v0"`` -> ``"A"``."""
    for scene in calvin_format.SCENE_NAMES:
        if env.lower() in (scene.lower(), f"calvin-{scene}".lower(), calvin_env_id(scene).lower()):
            return scene
    raise ValueError(f"unknown CALVIN scene {env!r}; expected calvin-A .. calvin-D")


# -- one episode --------------------------------------------------------------------------------
def _episode_seeds(config: CollectConfig, episode: int, attempt: int = 0) -> tuple[int, int, np.random.Generator]:
    """(env reset seed, expert seed, rng for the collector's own choices) of one episode."""
    key = [config.seed, SPLIT_CODES[config.split], episode] + ([attempt] if attempt else [])
    env_seq, agent_seq, choice_seq = np.random.SeedSequence(key).spawn(3)
    return int(env_seq.generate_state(1)[0]), int(agent_seq.generate_state(1)[0]), np.random.default_rng(choice_seq)


def _start_state(env, env_seed: int, rng: np.random.Generator, shelf_starts: float = 0.0) -> dict[str, np.ndarray]:
    """CALVIN's random block placement, with the door, drawer, switch and LED at random ends of
    their travel, so play starts from every combination the evaluation uses. The blocks are
    placed with the door at 0: a placement that the moved door cuts into (the env refuses to
    reset there) is redrawn from the env's continuing random stream. With probability
    ``shelf_starts`` the start is instead one of CALVIN's evaluation start states, drawn
    uniformly, with blocks on the shelf."""
    if shelf_starts and rng.random() < shelf_starts:
        states = initial_states()
        start = initial_obs(states[rng.integers(len(states))], env.layout, rng)
        env.reset(seed=env_seed, options=start)
        return start
    slider = env.layout.slider_travel * rng.integers(2)
    drawer = geometry.DRAWER_TRAVEL * rng.integers(2)
    bulb = rng.integers(2)
    led = rng.integers(2)
    obs, _ = env.reset(seed=env_seed)
    for _ in range(100):
        scene_obs = obs["scene_obs"].copy()
        scene_obs[0:6] = [slider, drawer, 0.0, geometry.SWITCH_TRAVEL * bulb, bulb, led]
        start = {"robot_obs": obs["robot_obs"].copy(), "scene_obs": scene_obs}
        try:
            env.reset(options=start)
        except ValueError:
            obs, _ = env.reset()
            continue
        return start
    raise RuntimeError(f"no block placement clear of the door in 100 draws (env seed {env_seed})")


def _frame_arrays(obs: dict[str, np.ndarray], applied: np.ndarray, next_obs: dict[str, np.ndarray],
                  config: CollectConfig) -> dict[str, np.ndarray]:
    def sized(image: np.ndarray, size: int | None) -> np.ndarray:
        return image if size is None else resize_rgb(image, size)

    arrays = {
        # CALVIN's absolute action at t is the TCP pose reached at t+1, plus the gripper command.
        "actions": np.concatenate([next_obs["robot_obs"][:6], applied[6:]]),
        "rel_actions": applied,
        "robot_obs": obs["robot_obs"],
        "scene_obs": obs["scene_obs"],
        "rgb_static": sized(obs["rgb_static"], config.static_size),
        "rgb_gripper": sized(obs["rgb_gripper"], config.gripper_size),
    }
    if "depth_static" in obs:
        arrays["depth_static"] = obs["depth_static"]
        arrays["depth_gripper"] = obs["depth_gripper"]
    return arrays


def _applied_action(action: np.ndarray) -> np.ndarray:
    """The action exactly as the env applies it: clipped, gripper binarised to +-1."""
    applied = np.clip(np.asarray(action, dtype=np.float64).reshape(7), -1.0, 1.0)
    applied[6] = 1.0 if applied[6] > 0 else -1.0
    return applied


def choose_windows(windows: Sequence[tuple[int, int]], frame_ids: np.ndarray, coverage: float,
                   rng: np.random.Generator, tasks: Sequence[str] | None = None) -> list[int]:
    """Indices of the windows (inclusive global frame ranges) to label: each taken if it brings
    the labelled fraction of ``frame_ids`` closer to ``coverage``. Chosen over the whole split,
    so recordings where the expert completed many tasks make up for those where it completed
    few. The visiting order is seeded and random; given each window's task, it goes round the
    tasks (every task's first window, in random order, then every task's second, ...) so that
    the labels are spread as evenly over the tasks as the candidates allow."""
    first = int(frame_ids.min()) if len(frame_ids) else 0
    covered = np.zeros(int(frame_ids.max()) - first + 1 if len(frame_ids) else 0, dtype=bool)
    target, count, chosen = coverage * len(frame_ids), 0, []
    order = rng.permutation(len(windows))
    if tasks is not None:
        seen: dict[str, int] = {}
        rounds = np.empty(len(windows), dtype=np.int64)
        for k in order:
            rounds[k] = seen[tasks[k]] = seen.get(tasks[k], -1) + 1
        order = order[np.argsort(rounds[order], kind="stable")]
    for k in order:
        start, end = windows[k][0] - first, windows[k][1] - first
        gain = int((~covered[start:end + 1]).sum())
        if abs(count + gain - target) < abs(count - target):
            covered[start:end + 1] = True
            count, chosen = count + gain, chosen + [int(k)]
    return sorted(chosen)


def record_episode(env, job: EpisodeJob, config: CollectConfig, split_dir: Path,
                   on_frames: Callable[[int], None] = lambda n: None) -> dict[str, Any]:
    """Record one episode into ``split_dir``; returns its manifest record. A physics blow-up
    (rare; deterministic, so it would recur on every resume) re-records the episode from the
    next attempt's seeds."""
    for attempt in range(MAX_ATTEMPTS):
        try:
            return run_episode(env, job, config, split_dir, on_frames, attempt)
        except PhysicsError as e:
            error = e
    raise CollectionError(f"episode {job.episode}: the physics blew up in {MAX_ATTEMPTS} attempts ({error})")


def run_episode(env, job: EpisodeJob, config: CollectConfig, split_dir: Path,
                on_frames: Callable[[int], None] = lambda n: None, attempt: int = 0) -> dict[str, Any]:
    """Record one attempt at an episode's frames into ``split_dir``; returns its record."""
    expert = import_module(EXPERT_MODULES.get(config.expert, config.expert))
    env_seed, agent_seed, rng = _episode_seeds(config, job.episode, attempt)
    paraphrases = instructions("train")
    start = _start_state(env, env_seed, rng, config.shelf_starts)
    obs, info = env.reset(options=start)
    # The env turns each block's euler angles into a quaternion and reports them back through
    # a matrix, which moves them by ~1e-16; recording the exact reset input as the first frame
    # makes "reset to frame 0, step rel_actions" reproduce the recording bit for bit.
    obs["scene_obs"] = start["scene_obs"]
    agent = expert.ScriptedAgent(seed=agent_seed, variation=config.variation)
    agent.attach(env)

    task = instruction = start_info = None
    task_start = task_steps = 0
    completed, failed, idle, reported = [], 0, 0, 0
    for t in range(job.length):
        if task is None:
            task, instruction = _next_task(agent, expert.feasible_tasks(env), paraphrases, rng, config.favour,
                                           getattr(expert, "PreconditionError", ValueError))
            start_info, task_start, task_steps = info, t, 0
        if task is None:  # nothing feasible: hold still and look again next step
            action, idle = np.array([0, 0, 0, 0, 0, 0, obs["robot_obs"][14]]), idle + 1
        else:
            action = agent.act(obs)
        applied = _applied_action(action)
        next_obs, _, _, _, next_info = env.step(applied)
        calvin_format.save_frame(calvin_format.frame_path(split_dir, job.start + t), _frame_arrays(obs, applied, next_obs, config),
                          compress=config.compress)
        obs, info = next_obs, next_info
        if task is not None:
            task_steps += 1
            if TASKS_BY_NAME[task].success(start_info, info):
                completed.append({"task": task, "ann": instruction, "start": task_start, "success": t + 1})
                task = None
            elif agent.done or task_steps >= config.task_steps:
                failed, task = failed + 1, None
        if t + 1 - reported >= PROGRESS_EVERY:
            on_frames(t + 1 - reported)
            reported = t + 1
    on_frames(job.length - reported)

    # The success frame must be recorded to end a window (a success on the very last step
    # is seen only by the observation after the episode).
    windows = [
        {"start": job.start + max(c["start"], c["success"] - config.window + 1), "end": job.start + c["success"],
         "task": c["task"], "ann": c["ann"]}
        for c in completed if c["success"] < job.length
    ]
    return {
        "episode": job.episode, "scene": job.scene, "start": job.start, "end": job.start + job.length - 1,
        "attempt": attempt, "tasks_completed": len(completed), "tasks_failed": failed, "idle_frames": idle,
        "windows": windows,  # every completed task's window; write_index_files labels a subset
    }


def task_weight(task: str) -> float:
    """How much more often than others the expert picks ``task`` when it is feasible.

    Uniform choice starves the tasks whose precondition rarely holds. Measured over 4,000
    frames each of A and C with uniform choice (about 80 frames between choices): a block is
    in hand (place_in_slider, place_in_drawer, stack_block) at 3-15% of choice points, a block
    on the shelf (lift_*_slider) at 5-23%, a block in the drawer or a stack (lift_*_drawer,
    push_into_drawer, unstack_block) at under 4%; every other task at 12-88%. Those rare tasks
    get weight 8, the table lifts (which lead to a block in hand) weight 2. (Correcting these
    weights further by a 45k-frame collection's completions per task family only moved the
    shortfall to other families: choice is zero-sum, and ``shelf_starts`` is the lever that
    adds completions.)
    """
    if task in ("place_in_slider", "place_in_drawer", "stack_block", "unstack_block", "push_into_drawer") \
            or task.endswith(("_slider", "_drawer")) and task.startswith("lift_"):
        return 8.0
    if task.startswith("lift_") and task.endswith("_table"):
        return 2.0
    return 1.0


def _next_task(agent, feasible: Sequence[str], paraphrases: dict[str, list[str]], rng: np.random.Generator,
               favour: Sequence[str], precondition_error: type[Exception]) -> tuple[str | None, str | None]:
    """A feasible task the expert accepts, drawn by :func:`task_weight` (times FAVOUR_WEIGHT for
    the ``favour`` tasks), with a random training paraphrase."""
    if not feasible:
        return None, None
    names = [get_task(name).name for name in feasible]  # ValueError naming an unknown task
    weights = np.array([task_weight(name) * (FAVOUR_WEIGHT if name in favour else 1.0) for name in names])
    for k in rng.choice(len(names), size=len(names), replace=False, p=weights / weights.sum()):
        task = names[k]
        sentences = paraphrases[task]
        instruction = sentences[rng.integers(len(sentences))]
        try:
            agent.reset(instruction)
        except precondition_error:  # the expert disagrees that the task is feasible now
            continue
        return task, instruction
    return None, None


def make_env(scene: str, depth: bool) -> CalvinEnv:
    return CalvinEnv(scene=scene, obs_mode="rgbd" if depth else "rgb")


# -- running episodes, in this process or in workers ------------------------------------------------
def _episodes_here(jobs: Sequence[EpisodeJob], config: CollectConfig, split_dir: Path,
                   on_frames: Callable[[int], None]) -> Iterator[dict[str, Any]]:
    envs: dict[str, Any] = {}
    try:
        for job in jobs:
            if job.scene not in envs:
                envs[job.scene] = make_env(job.scene, config.depth)
            yield record_episode(envs[job.scene], job, config, split_dir, on_frames)
    finally:
        for env in envs.values():
            env.close()


def _worker_main(config: CollectConfig, split_dir: Path, jobs: mp.Queue, results: mp.Queue) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends workers
    try:
        for record in _episodes_here(queued_jobs(jobs), config, split_dir, lambda n: results.put(("frames", n))):
            results.put(("episode", record))
        results.put(("done", None))
    except BaseException:  # noqa: BLE001 - the parent gets the traceback and raises
        results.put(("crash", traceback.format_exc()))


def _episodes_in_workers(jobs: Sequence[EpisodeJob], config: CollectConfig, split_dir: Path, workers: int,
                         on_frames: Callable[[int], None]) -> Iterator[dict[str, Any]]:
    # Episodes are handed out one at a time: which worker records one does not change its bytes.
    for kind, payload in stream_job_messages(_worker_main, (config, split_dir), jobs, workers, "susie-bench-collect",
                                             CollectionError):
        if kind == "frames":
            on_frames(payload)
        else:  # "episode"
            yield payload


def _ray_task(config: CollectConfig, split_dir: Path, jobs: Sequence[EpisodeJob]) -> list[dict[str, Any]]:
    return list(_episodes_here(jobs, config, split_dir, lambda n: None))


def _episodes_on_ray(jobs: Sequence[EpisodeJob], config: CollectConfig, split_dir: Path, address: str | None,
                     max_in_flight: int | None, on_frames: Callable[[int], None]) -> Iterator[dict[str, Any]]:
    # One episode per task: the worker writes its files into split_dir (so a cluster of several
    # machines needs split_dir on a filesystem they share) and returns the record; a task that
    # loses its worker is re-run by Ray and writes the same bytes again.
    with connected(address) as ray:
        try:
            for record in run_batches(ray, _ray_task, (config, split_dir), [[job] for job in jobs],
                                      max_in_flight=max_in_flight):
                on_frames(record["end"] - record["start"] + 1)
                yield record
        except RayTaskFailed as e:
            raise CollectionError(f"episode {e.batch[0].episode}: the Ray task failed:\n{e.error}") from None


# -- the split directory ------------------------------------------------------------------------
@dataclass
class Manifest:
    """``collection.json``: the config, each finished episode's record, and the complete flag."""

    config: dict[str, Any]
    episodes: dict[str, dict[str, Any]] = field(default_factory=dict)  # "0000012" -> record
    complete: bool = False

    def to_json(self) -> dict[str, Any]:
        done = sorted(self.episodes.values(), key=lambda r: r["episode"])
        return {
            "format": "calvin", "version": MANIFEST_VERSION, "complete": self.complete,
            "block_order": list(calvin_format.OUR_BLOCK_ORDER), "config": self.config,
            "frames_done": sum(r["end"] - r["start"] + 1 for r in done), "episodes": self.episodes,
        }


def _open_split(split_dir: Path, config: CollectConfig, resume: bool) -> Manifest:
    path = split_dir / calvin_format.MANIFEST_FILE
    if resume and path.exists():
        stored = json.loads(path.read_text())
        if stored.get("version") != MANIFEST_VERSION or stored.get("config") != config.to_json():
            raise OutputDirError(
                f"cannot resume {split_dir}: it was collected with different settings "
                f"({stored.get('config')}); use the original settings or a new --out"
            )
        for tmp in split_dir.rglob("*.tmp"):  # a kill can leave a temporary file behind
            tmp.unlink()
        return Manifest(stored["config"], stored["episodes"], stored["complete"])
    if split_dir.exists() and any(split_dir.iterdir()):
        raise OutputDirError(f"{split_dir} is not empty; pass --resume to continue it, or choose a new --out")
    split_dir.mkdir(parents=True, exist_ok=True)
    manifest = Manifest(config.to_json())
    calvin_format.write_manifest(split_dir, manifest)
    return manifest


def label_seed(config: CollectConfig) -> np.random.SeedSequence:
    # spawn_key keeps this stream apart from every episode's SeedSequence([seed, split, episode])
    return np.random.SeedSequence([config.seed, SPLIT_CODES[config.split]], spawn_key=(1,))


def write_index_files(split_dir: Path, config: CollectConfig, records: Sequence[dict[str, Any]],
                      embed_fn: Callable[[list[str]], np.ndarray] = embed) -> None:
    """ep_start_end_ids.npy, scene_info.npy and the language annotations of ``records``
    (finished episodes, in order): a seeded subset of their windows covering about
    ``config.coverage`` of their frames."""
    ep_start_end = np.array([[r["start"], r["end"]] for r in records], dtype=np.int64).reshape(-1, 2)
    scene_info: dict[str, list[int]] = {}
    for r in records:
        name = calvin_format.SCENE_NAMES[r["scene"]]
        first, _ = scene_info.get(name, [r["start"], r["end"]])
        scene_info[name] = [first, r["end"]]  # parts are contiguous, so a scene is one range
    candidates = [w for r in records for w in r["windows"]]
    frame_ids = np.concatenate([np.arange(s, e + 1) for s, e in ep_start_end]) if len(records) else np.zeros(0, int)
    chosen = choose_windows([(w["start"], w["end"]) for w in candidates], frame_ids, config.coverage,
                            np.random.default_rng(label_seed(config)), [w["task"] for w in candidates])
    annotations = [candidates[k] for k in chosen]
    sentences = [a["ann"] for a in annotations]
    embeddings = embed_fn(sentences) if sentences else np.zeros((0, 384), np.float32)
    lang = calvin_format.language_annotations([(a["start"], a["end"]) for a in annotations], sentences,
                                       [a["task"] for a in annotations], embeddings)
    # Language first and the episode list last: a reader that sees an episode range sees the
    # annotations inside it.
    calvin_format.save_npy(split_dir / calvin_format.LANG_DIR / calvin_format.LANG_FILE, lang)
    calvin_format.save_npy(split_dir / calvin_format.SCENE_INFO_FILE, scene_info)
    calvin_format.save_npy(split_dir / calvin_format.EP_START_END_FILE, ep_start_end)


def collect_split(root: str | os.PathLike, config: CollectConfig, *, workers: int | None = None, resume: bool = False,
                  progress: bool = True, embed_fn: Callable[[list[str]], np.ndarray] = embed,
                  backend: str = "local", address: str | None = None) -> Path:
    """Collect (or finish collecting) ``<root>/<config.split>``; returns the split directory.

    ``backend="local"``: ``workers`` processes here (default 1); ``"ray"``: one Ray task per
    episode on the cluster at ``address`` (``None``: a private local instance), at most
    ``workers`` in flight (default: as many as the cluster runs). The bytes do not depend on
    either.
    """
    from tqdm import tqdm

    if backend not in ("local", "ray"):
        raise ValueError(f"unknown backend {backend!r}: local or ray")
    if backend == "ray":
        import_ray()
    elif address is not None:
        raise ValueError("address is for the ray backend")

    split_dir = Path(root) / config.split
    manifest = _open_split(split_dir, config, resume)
    jobs = plan_episodes(config)
    todo = [job for job in jobs if f"{job.episode:07d}" not in manifest.episodes]
    done_frames = sum(r["end"] - r["start"] + 1 for r in manifest.episodes.values())
    bar = tqdm(total=config.frames, initial=done_frames, unit="frame", disable=not progress,
               desc=f"{config.split} {'+'.join(s for s, _ in config.parts)}", dynamic_ncols=True)
    try:
        if backend == "ray":
            episodes = _episodes_on_ray(todo, config, split_dir, address, workers, bar.update) if todo else iter(())
        elif (workers or 1) == 1:
            episodes = _episodes_here(todo, config, split_dir, bar.update)
        else:
            episodes = _episodes_in_workers(todo, config, split_dir, workers, bar.update)
        prefix = _done_prefix(jobs, manifest)
        for record in episodes:
            manifest.episodes[f"{record['episode']:07d}"] = record
            calvin_format.write_manifest(split_dir, manifest)
            if _done_prefix(jobs, manifest) != prefix:
                prefix = _done_prefix(jobs, manifest)
                write_index_files(split_dir, config, prefix, embed_fn)
    finally:
        bar.close()
    if len(manifest.episodes) != len(jobs):
        raise CollectionError(f"{split_dir}: {len(jobs) - len(manifest.episodes)} episodes missing")
    write_index_files(split_dir, config, _done_prefix(jobs, manifest), embed_fn)
    manifest.complete = True
    calvin_format.write_manifest(split_dir, manifest)
    return split_dir


def windows_per_task(split_dir: str | os.PathLike) -> dict[str, dict[str, tuple[int, int]]]:
    """Per task and scene letter, (completed task windows, labelled windows) of a split that
    this module collected."""
    split_dir = Path(split_dir)
    manifest = json.loads((split_dir / calvin_format.MANIFEST_FILE).read_text())
    lang = np.load(split_dir / calvin_format.LANG_DIR / calvin_format.LANG_FILE, allow_pickle=True).item()
    scene_of: dict[int, str] = {}
    counts: dict[str, dict[str, list[int]]] = {task.name: {} for task in TASKS_BY_NAME.values()}
    for record in manifest["episodes"].values():
        for w in record["windows"]:
            scene_of[w["end"]] = record["scene"]
            counts[w["task"]].setdefault(record["scene"], [0, 0])[0] += 1
    for (_, end), task in zip(lang["info"]["indx"], lang["language"]["task"]):
        counts[task].setdefault(scene_of[end], [0, 0])[1] += 1
    return {task: {scene: (c[0], c[1]) for scene, c in sorted(by_scene.items())} for task, by_scene in counts.items()}


def format_windows_per_task(counts: dict[str, dict[str, tuple[int, int]]]) -> str:
    """A Markdown table: one row per task, labelled / completed windows per scene."""
    scenes = sorted({scene for by_scene in counts.values() for scene in by_scene})
    lines = ["| task | " + " | ".join(f"{s}: labelled / completed" for s in scenes) + " |",
             "|---|" + "---|" * len(scenes)]
    for task, by_scene in counts.items():
        cells = [f"{by_scene.get(s, (0, 0))[1]} / {by_scene.get(s, (0, 0))[0]}" for s in scenes]
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _done_prefix(jobs: Sequence[EpisodeJob], manifest: Manifest) -> list[dict[str, Any]]:
    records = []
    for job in jobs:
        record = manifest.episodes.get(f"{job.episode:07d}")
        if record is None:
            break
        records.append(record)
    return records


def zero_shot_configs(frames: int, val_frames: int, first_index: int = 0,
                      **settings: Any) -> tuple[CollectConfig, ...]:
    """CALVIN's ABC -> D split: training from A, B and C (``frames`` split evenly), validation
    from D, its frame indices continuing after training's (none with ``val_frames=0``)."""
    share, extra = divmod(frames, 3)
    parts = tuple((scene, share + (i < extra)) for i, scene in enumerate("ABC") if share + (i < extra) > 0)
    training = CollectConfig(split="training", parts=parts, first_index=first_index, **settings)
    if not val_frames:
        return (training,)
    validation = CollectConfig(split="validation", parts=(("D", val_frames),),
                               first_index=first_index + frames, **settings)
    return training, validation
