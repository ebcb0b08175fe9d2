"""``evaluate()``: CALVIN's long-horizon evaluation of one agent, resumable and parallel;
``evaluate_single_task()``: the per-task protocol of SuSIE's Table 3 on the same machinery.
How either run is carried out and recorded (seed, workers, run directory, videos, ...) is one
frozen :class:`EvalOptions`."""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import inspect
import json
import logging
import os
import pickle
import platform
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm.auto import tqdm

from susie_bench.agents.base import DEFAULT_BATCH_SIZE, agent_obs_mode, check_agent, is_batch_agent
from susie_bench.agents.registry import agent_target, load_agent_class
from susie_bench.envs import env_action_convention, env_scene, resolve_env_id
from susie_bench.evaluation.backends import ChainBackend, LocalBackend, make_backend
from susie_bench.evaluation.chain_runner import ChainJob, ChainSettings, default_task_suite, load_task_suite
from susie_bench.evaluation.errors import AgentError, RunConfigError
from susie_bench.evaluation.metrics import SCORED_STATUSES
from susie_bench.evaluation.protocols import (
    CHAINED_EP_LEN,
    SINGLE_TASK_EP_LEN,
    TABLE_3_TASKS,
    ChainedProtocol,
    SingleTaskProtocol,
)
from susie_bench.evaluation.rundir import RunDirectory
from susie_bench.evaluation.plans import PLANS_DIR
from susie_bench.evaluation.subgoals import SUBGOALS_DIR
from susie_bench.evaluation.workers import AgentRecipe
from susie_bench.provenance import git_revision, model_dir_sha256, tree_sha256

INSTRUCTION_SETS = ("eval", "train")
logger = logging.getLogger(__name__)


@dataclass
class EvaluationResult:
    results: dict[str, Any]  # the content of results.json
    chains: list[dict[str, Any]]  # one record per chain, in chain order
    out_dir: Path | None

    @property
    def avg_seq_len(self) -> float:
        return self.results["avg_seq_len"]

    @property
    def chain_sr(self) -> dict[str, float]:
        return self.results["chain_sr"]

    @property
    def success_rates(self) -> dict[str, float]:
        """Single-task runs: task -> share of its episodes that succeeded."""
        return self.results["success_rates"]

    @property
    def average_success_rate(self) -> float:
        """Single-task runs: the mean of the per-task success rates."""
        return self.results["average_success_rate"]


# -- resolving the run's settings ----------------------------------------------------------------
def _load_instructions(suite: Any, which: str) -> tuple[dict[str, list[str]], dict[str, str]]:
    """The phrasings per task and how results.json names them (set name and content hash)."""
    phrasings = {task: list(sentences) for task, sentences in sorted(suite.instructions(which).items())}
    for task, sentences in phrasings.items():
        if not sentences or not all(isinstance(s, str) and s for s in sentences):
            raise ValueError(f"instruction set {which!r} has no usable phrasing for task {task!r}")
    label = which if which in INSTRUCTION_SETS else f"file:{Path(which).name}"
    digest = hashlib.sha256(json.dumps(phrasings, sort_keys=True).encode()).hexdigest()
    return phrasings, {"set": label, "sha256": digest}


def _versions() -> dict[str, str]:
    import mujoco

    import susie_bench

    return {
        "susie_bench": susie_bench.__version__,
        "mujoco": mujoco.__version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def source_fingerprint() -> str:
    """sha256 over susie_bench's own files (code and bundled data), to tell a resumed run whether
    the code changed under it; the git revision alone misses uncommitted edits."""
    return tree_sha256(Path(__file__).resolve().parents[1], (".py", ".json", ".npz", ".txt"))


def _checkpoint_digests(model_dirs: Mapping[str, str | os.PathLike]) -> dict[str, dict[str, str]]:
    """Each model directory the agent loads (by option): its path, relative to the package for a
    shipped one, and the digest of its configs and weights, so results say which weights made them."""
    package_dir = Path(__file__).resolve().parents[1]
    digests = {}
    for option, path in model_dirs.items():
        if not Path(path).is_dir():  # said here, before any run directory or worker exists
            raise RunConfigError(f"{option}={path}: no such model directory")
        try:
            shown = str(Path(package_dir.name) / Path(path).resolve().relative_to(package_dir))
        except ValueError:
            shown = str(path)
        digests[option] = {"path": shown, "sha256": model_dir_sha256(path)}
    return digests


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


RunProtocol = ChainedProtocol | SingleTaskProtocol


@dataclass(frozen=True)
class EvalOptions:
    """How a run is carried out and recorded, whichever its protocol: what :func:`evaluate` and
    :func:`evaluate_single_task` take besides the agent, the env and the protocol's own numbers.
    Either takes it as ``options=`` and each field by keyword too (a keyword wins over
    ``options``'s field): ``evaluate(agent, "calvin-D", 10, seed=3)`` is
    ``evaluate(agent, "calvin-D", 10, options=EvalOptions(seed=3))``.

    Attributes:
        seed: the run seed; every chain's randomness derives from (seed, chain index).
        workers: processes that run chains (default 1); with ``backend="ray"``, the most Ray
            tasks in flight at once (default: as many as the cluster's CPUs run). The numbers
            do not depend on it.
        backend: ``"local"`` (processes on this machine), ``"ray"`` (tasks on a Ray cluster,
            see :mod:`susie_bench.evaluation.backends`) or a backend object; the numbers do
            not depend on it.
        address: the Ray cluster to join (``None``: start a local loopback-only instance).
        agent_kwargs: the arguments of an agent given by name or ``"module:Class"`` (one is
            built per worker).
        out_dir: where ``results.json``, ``chains.jsonl`` and ``videos/`` go; ``None`` keeps
            the run in memory. Must be empty or missing unless ``resume``.
        resume: continue the run in ``out_dir`` (same settings), skipping its finished chains.
        instructions: ``"eval"`` (one held-out phrasing per task), ``"train"`` (a paraphrase
            drawn per instruction) or the path of an instruction file.
        video: film the first ``video`` chains into ``out_dir/videos/chain_XXXX.mp4`` (a
            single-task run: the first ``video`` episodes of every task, ``TASK_XXXX.mp4``).
        batch_size: lockstep slots for an agent with ``act_batch`` (default: its
            ``batch_size`` attribute, else 8).
        task_suite: the module that defines tasks and chains (default: the env's; CALVIN's for
            the CALVIN scenes, which alone have chains).
        progress: show a progress bar with the running success rates.
        command: the command line that started the run, recorded in ``results.json``
            (``susie-bench run`` passes its own).
        subgoals: for an agent with the ``new_subgoal`` hook (SuSIE), draw the first
            ``subgoals`` chains' (single-task: every task's first episodes') subgoals into
            ``out_dir/subgoals/`` (one PNG per instruction: current frame | subgoal | frame
            reached 20 steps later; see :mod:`susie_bench.evaluation.subgoals`).
        plans: for an agent with the ``new_plan`` hook (UniPi), film the first ``plans``
            chains' (single-task: every task's first episodes') video plans into
            ``out_dir/plans/`` (one mp4 per instruction: each generated clip beside the real
            frames of the same steps; see :mod:`susie_bench.evaluation.plans`).
        threads: each local worker's thread pools (torch's, OpenMP's, BLAS's, Mesa's
            rasteriser's); default: its share of the cores (all of them for one worker, which
            runs in this process), each of several workers pinned to cores of its own. An
            agent's own ``threads`` argument overrides torch's. Recorded in ``results.json``
            as ``threads_per_worker`` and kept by ``resume``: a network's rounding can depend
            on its thread count, so the numbers do not depend on ``workers`` at equal threads.
    """

    seed: int = 0
    workers: int | None = None
    backend: str | ChainBackend = "local"
    address: str | None = None
    agent_kwargs: Mapping[str, Any] | None = None
    out_dir: str | os.PathLike | None = None
    resume: bool = False
    instructions: str = "eval"
    video: int = 0
    batch_size: int | None = None
    task_suite: str | None = None
    progress: bool = True
    command: str | None = None
    subgoals: int = 0
    plans: int = 0
    threads: int | None = None

    @classmethod
    def of(cls, options: EvalOptions | None, settings: Mapping[str, Any]) -> EvalOptions:
        """``options`` (default: the defaults) with the fields named in ``settings`` replaced;
        TypeError names a keyword that is no field."""
        if options is not None and not isinstance(options, EvalOptions):
            raise TypeError(f"options must be an EvalOptions, got {type(options).__name__}")
        unknown = sorted(set(settings) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise TypeError(f"unexpected keyword argument{'s' * (len(unknown) > 1)} {', '.join(map(repr, unknown))} "
                            f"(the options are EvalOptions' fields)")
        return dataclasses.replace(options or cls(), **settings)


@dataclass
class _Plan:
    protocol: RunProtocol
    recipe: AgentRecipe
    agent_label: str
    settings: ChainSettings
    jobs: list[ChainJob]
    run_settings: dict[str, Any]  # what results.json records (--resume checks protocol.resume_keys)


def _plan(protocol: RunProtocol, agent: Any, env_id: str, ep_len: int, backend: ChainBackend, options: EvalOptions,
          run_dir: RunDirectory | None) -> _Plan:
    seed, video, subgoals, plans, batch_size = (options.seed, options.video, options.subgoals, options.plans,
                                                options.batch_size)
    video_dir = run_dir.videos_path if run_dir else None
    subgoal_dir = run_dir.path / SUBGOALS_DIR if run_dir else None
    plan_dir = run_dir.path / PLANS_DIR if run_dir else None
    for name, value, minimum in (("ep_len", ep_len, 1), ("seed", seed, 0), ("video", video, 0),
                                 ("subgoals", subgoals, 0), ("plans", plans, 0)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < minimum:
            raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    protocol.check(video)
    if video and video_dir is None:
        raise ValueError("videos need an output directory (out_dir)")
    # the first K chains, or K episodes of each task
    limit = getattr(protocol, "num_chains", None) or getattr(protocol, "episodes", None) or protocol.num_jobs
    if subgoals > limit:
        raise ValueError(f"subgoals={subgoals} asks for more {protocol.unit}s than the run has ({limit})")
    if subgoals and subgoal_dir is None:
        raise ValueError("subgoal pictures need an output directory (out_dir)")
    if plans > limit:
        raise ValueError(f"plans={plans} asks for more {protocol.unit}s than the run has ({limit})")
    if plans and plan_dir is None:
        raise ValueError("plan videos need an output directory (out_dir)")

    if isinstance(agent, str):
        agent_cls = load_agent_class(agent)
        kwargs = dict(options.agent_kwargs or {})
        try:
            inspect.signature(agent_cls).bind(**kwargs)
        except TypeError as e:
            raise TypeError(f"agent {agent!r} does not take these arguments {kwargs}: {e}") from None
        except ValueError:  # no signature to check (a builtin); construction will tell
            pass
        # Optional attributes are read from the class, so every process agrees on them; an agent
        # whose attributes depend on its arguments (the remote agent's on its server) describes them.
        described, agent_meta = agent_cls, {"name": agent, "target": agent_target(agent), "kwargs": kwargs}
        if callable(getattr(agent_cls, "describe", None)):
            try:
                attributes = dict(agent_cls.describe(**kwargs))
            except Exception as e:  # said before any run directory or worker exists
                raise RunConfigError(f"agent {agent!r}: {e}") from e
            described = type(agent_cls.__name__, (agent_cls,), attributes)
            agent_meta["described"] = attributes
        recipe = AgentRecipe(name=agent, kwargs=kwargs)
        model_dirs = agent_cls.model_dirs(**kwargs) if hasattr(agent_cls, "model_dirs") else {}
    else:
        if options.agent_kwargs:
            raise ValueError("agent_kwargs only apply to an agent given by name")
        check_agent(agent)
        if backend.sends_agent:
            try:
                pickle.dumps(agent)
            except Exception as e:
                what = "workers > 1" if isinstance(backend, LocalBackend) else f"the {backend.name} backend"
                raise TypeError(
                    f"{what} sends the agent to each worker, but it cannot be pickled ({e}); "
                    "pass the agent by name (or 'module:Class') so each worker builds its own"
                ) from None
        recipe, described = AgentRecipe(instance=agent), agent
        target = f"{type(agent).__module__}:{type(agent).__qualname__}"
        agent_meta = {"name": target, "target": target, "kwargs": None}
        model_dirs = getattr(agent, "checkpoints", {})

    obs_mode = agent_obs_mode(described)
    if subgoals and not callable(getattr(described, "new_subgoal", None)):
        raise ValueError(f"subgoals={subgoals}: agent {agent_meta['name']!r} makes no subgoal images "
                         "(it has no new_subgoal(slot) method)")
    if plans and not callable(getattr(described, "new_plan", None)):
        raise ValueError(f"plans={plans}: agent {agent_meta['name']!r} makes no video plans "
                         "(it has no new_plan(slot) method)")
    if is_batch_agent(described):
        batch_size = batch_size if batch_size is not None else getattr(described, "batch_size", DEFAULT_BATCH_SIZE)
        if not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    elif batch_size not in (None, 1):
        raise ValueError(f"batch_size={batch_size} needs an agent with act_batch(observations, slots)")
    else:
        batch_size = 1

    env_id, task_suite, suite = _resolve_suite(env_id, options.task_suite)
    convention, env_convention = getattr(described, "action_convention", None), env_action_convention(env_id)
    if convention is not None and convention != env_convention:
        raise RunConfigError(f"agent {agent_meta['name']!r} gives {convention!r}-convention actions (its policy was "
                             f"trained on such data) and {env_id} takes {env_convention!r} ones; "
                             "evaluate it in an env of its own family, or train it on this env's data")
    scene = env_scene(env_id)
    phrasings, instruction_meta = _load_instructions(suite, options.instructions)
    jobs = protocol.jobs(suite, phrasings, seed, video, scene)
    if subgoals:  # the first `subgoals` chains (single-task: episodes of each task), named like their videos
        jobs = [dataclasses.replace(job, subgoal_name=_job_stem(job)) if _job_number(job) < subgoals else job
                for job in jobs]
    if plans:
        jobs = [dataclasses.replace(job, plan_name=_job_stem(job)) if _job_number(job) < plans else job for job in jobs]
    settings = ChainSettings(
        env_id=env_id, scene=scene, obs_mode=obs_mode, ep_len=ep_len, seed=seed, task_suite=task_suite,
        instructions=phrasings, batch_size=batch_size,
        video_dir=str(video_dir) if video_dir is not None else None,
        video_chains=sum(job.video_name is not None for job in jobs),
        subgoal_dir=str(subgoal_dir) if subgoal_dir is not None else None,
        plan_dir=str(plan_dir) if plan_dir is not None else None,
    )
    run_settings = {
        "agent": agent_meta, "env": env_id, "scene": scene, "seed": seed, "ep_len": ep_len,
        **protocol.settings(), "instructions": instruction_meta, "task_suite": task_suite,
        "obs_mode": obs_mode, "agent_checkpoints": _checkpoint_digests(model_dirs),
        # A network's float rounding can depend on its thread count (SuSIE's subgoal model's
        # does, by ~3e-6), so this is part of what a resume must keep.
        "threads_per_worker": getattr(backend, "threads_per_worker", None),
    }
    return _Plan(protocol, recipe, agent_meta["name"], settings, jobs, run_settings)


def _resolve_suite(env_id: str, task_suite: str | None) -> tuple[str, str, Any]:
    """(env id, task suite name, the suite): the suite named, or the env's own by default
    (:func:`~susie_bench.evaluation.chain_runner.default_task_suite`)."""
    env_id = resolve_env_id(env_id)
    task_suite = task_suite if task_suite is not None else default_task_suite(env_id)
    return env_id, task_suite, load_task_suite(task_suite)


# -- the run -------------------------------------------------------------------------------------
def evaluate(agent: Any, env_id: str, num_chains: int, ep_len: int = CHAINED_EP_LEN, *,
             options: EvalOptions | None = None, **settings: Any) -> EvaluationResult:
    """Run CALVIN's long-horizon evaluation: ``num_chains`` chains of 5 instructions each.

    Args:
        agent: a registered agent name or ``"module:Class"`` (built with ``agent_kwargs``, one
            per worker), or an agent object (see :mod:`susie_bench.agents.base`).
        env_id: ``"calvin-D"`` (any scene alias) or a registered gymnasium id.
        num_chains: how many of CALVIN's evaluation chains (CALVIN's sampling for that count).
        ep_len: steps allowed per instruction (CALVIN and SuSIE: 360).
        options: how the run is carried out and recorded (:class:`EvalOptions`: seed, workers,
            backend, ``out_dir``, ``resume``, videos, ...; default: its defaults).
        **settings: any of :class:`EvalOptions`' fields by keyword (``seed=3``,
            ``out_dir="results/x"``), over ``options``'s.

    Returns the metrics (CALVIN's ``avg_seq_len``, ``chain_sr``, ``task_info``) with the run's
    metadata, and the chain records. Raises :class:`AgentError` when the agent fails (the run
    is then left incomplete and resumable), :class:`RunConfigError` for bad settings.
    """
    return _evaluate(ChainedProtocol(num_chains), agent, env_id, ep_len, EvalOptions.of(options, settings))


def evaluate_single_task(agent: Any, env_id: str, episodes: int | None = None, tasks: Sequence[str] | None = None,
                         ep_len: int | None = None, *, options: EvalOptions | None = None,
                         **settings: Any) -> EvaluationResult:
    """Run the single-task protocol: ``episodes`` episodes of each task (SuSIE's Table 3 in
    CALVIN; the real-world Tables 2-4 in the WidowX scenes).

    Each episode is a chain of one instruction, run by the same machinery as :func:`evaluate`
    (so workers, backends, lockstep batching, resume and videos behave the same): a start state
    from which the task is feasible, chosen by (seed, task, episode) alone (see
    :mod:`susie_bench.evaluation.protocols`), one instruction (a phrasing of the task drawn by
    seed, as in the chains), ``ep_len`` steps, success by the task's success test. In a WidowX
    scene episode ``k`` is the suite's fixed trial ``k`` (the same placements in every run).

    Args:
        episodes: episodes per task (required in CALVIN; WidowX default: the paper's 10 trials).
        tasks: task names (CALVIN default: Table 3's ``move_slider_left``, ``turn_on_lightbulb``,
            ``open_drawer``, ``turn_on_led``, each feasible from some start state; WidowX
            default: the scene's tasks).
        ep_len: steps allowed per episode (CALVIN default: the paper's Table 3 budget, 144;
            WidowX: the trial budget, 120).
        options, **settings: as :func:`evaluate`'s (:class:`EvalOptions`); ``video``,
            ``subgoals`` and ``plans`` count every task's first episodes.

    The other arguments are :func:`evaluate`'s. ``results.json`` holds ``success_rates`` and
    ``task_info`` per task, ``average_success_rate`` and the run's metadata; ``chains.jsonl``
    one record per episode.
    """
    options = EvalOptions.of(options, settings)
    if isinstance(tasks, str):  # tuple("open_drawer") would be its letters
        raise RunConfigError(f"tasks must be a sequence of task names, not the string {tasks!r}")
    try:
        env_id, task_suite, suite = _resolve_suite(env_id, options.task_suite)
        if hasattr(suite, "trial_start"):  # fixed trials (the WidowX scenes)
            tasks = tuple(tasks) if tasks is not None else tuple(suite.scene_tasks(env_scene(env_id)))
            episodes = episodes if episodes is not None else suite.TRIALS_PER_TASK
            ep_len = ep_len if ep_len is not None else suite.TRIAL_STEPS
            protocol = SingleTaskProtocol(tasks, episodes, fixed_trials=True)
        else:
            if episodes is None:
                raise ValueError("episodes (per task) is required for this task suite")
            protocol = SingleTaskProtocol(tuple(tasks) if tasks is not None else TABLE_3_TASKS, episodes)
            ep_len = ep_len if ep_len is not None else SINGLE_TASK_EP_LEN
    except (ValueError, TypeError, ImportError, gym.error.Error) as e:
        raise RunConfigError(str(e)) from e
    return _evaluate(protocol, agent, env_id, ep_len, dataclasses.replace(options, task_suite=task_suite))


def _job_number(job: ChainJob) -> int:
    """A job's place among those of its kind: the chain index, or a single-task episode's number."""
    return job.episode if job.episode is not None else job.index


def _job_stem(job: ChainJob) -> str:
    return f"{job.tasks[0]}_{job.episode:04d}" if job.episode is not None else f"chain_{job.index:04d}"


def _evaluate(protocol: RunProtocol, agent: Any, env_id: str, ep_len: int, options: EvalOptions) -> EvaluationResult:
    """Either protocol's run: plan its jobs, step them on the backend, write the run directory."""
    workers = options.workers
    run_dir = RunDirectory(options.out_dir) if options.out_dir is not None else None
    try:
        if workers is not None and (not isinstance(workers, (int, np.integer)) or isinstance(workers, bool)
                                    or workers < 1):
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        threads = options.threads
        if options.resume and threads is None and run_dir is not None and options.backend == "local":
            threads = run_dir.stored_setting("threads_per_worker")  # a resume keeps the run's threads
        chain_backend = make_backend(options.backend, workers, options.address, threads)
        plan = _plan(protocol, agent, env_id, ep_len, chain_backend, options, run_dir)
    except (ValueError, TypeError, ImportError, OSError, gym.error.Error) as e:
        if isinstance(e, RunConfigError):
            raise
        raise RunConfigError(str(e)) from e

    records: dict[int, dict[str, Any]] = {}
    started_at, elapsed_before = _now(), 0.0
    commands = {"command": options.command}
    if run_dir is not None:
        if options.resume and run_dir.check_resumable():
            stored, old_records = run_dir.load_for_resume(plan.run_settings, protocol.resume_keys)
            for record in old_records:
                _check_stored_record(record, plan.jobs, run_dir)
                if record["status"] in SCORED_STATUSES:
                    records[record["chain"]] = record
            started_at, elapsed_before = stored["started_at"], stored["elapsed_s"]
            commands = _commands_after_resume(stored, options.command)
            _note_videos_of_finished_jobs(plan, options.video, records, run_dir)
            if stored.get("source_sha256") != source_fingerprint():
                logger.warning(
                    "susie_bench's sources changed since this run started (git revision %s, now %s); "
                    "its finished %ss ran on the old code", stored.get("git_revision"),
                    git_revision()["git_revision"], protocol.unit,
                )
        else:
            run_dir.create()
            if options.resume:
                logger.warning("no run in %s to resume; starting a new one", run_dir.path)

    session_start = time.monotonic()
    provenance = {
        "seeds": {"run": options.seed, **protocol.seed_rules},  # each chain record has its seeds too
        "versions": _versions(),
        **git_revision(),
        "source_sha256": source_fingerprint(),
    }

    def results_json(agent_error: Mapping[str, Any] | None = None) -> dict[str, Any]:
        ordered = [records[i] for i in sorted(records)]
        results = protocol.summarize(ordered)
        results["complete"] = len(records) == protocol.num_jobs and agent_error is None
        results.update(plan.run_settings)
        results.update(provenance)
        results.update(commands)
        results.update(
            backend=chain_backend.name, workers=getattr(chain_backend, "workers", workers),
            batch_size=plan.settings.batch_size, started_at=started_at,
            updated_at=_now(), elapsed_s=round(elapsed_before + time.monotonic() - session_start, 3),
        )
        if agent_error is not None:
            results["agent_error"] = dict(agent_error)
        return results

    def save(agent_error: Mapping[str, Any] | None = None) -> None:
        if run_dir is not None:
            run_dir.write_results(results_json(agent_error))

    todo = [job for job in plan.jobs if job.index not in records]
    save()
    bar = tqdm(total=protocol.num_jobs, initial=len(records), unit=protocol.unit, disable=not options.progress,
               desc=f"{plan.agent_label} on {plan.settings.env_id}", dynamic_ncols=True)
    # The agent is built only now that the run is known to go ahead (it may load a model).
    source = chain_backend.chains(plan.recipe, plan.settings, todo)
    try:
        for record in source:
            if run_dir is not None:
                run_dir.append_chain(record)
            if record["status"] == "agent_error":
                save(agent_error={"chain": record["chain"], **record["error"]})
                raise AgentError(plan.agent_label, record)
            records[record["chain"]] = record
            save()
            bar.set_postfix_str(protocol.progress(records.values()), refresh=False)
            bar.update(1)
    finally:
        bar.close()
        close = getattr(source, "close", None)
        if close is not None:  # a generator: ends its workers now, not whenever it is collected
            close()

    chains = [records[i] for i in sorted(records)]
    results = results_json()
    if run_dir is not None:
        run_dir.rewrite_chains(chains)  # the final file: one record per chain, in chain order
        run_dir.write_results(results)
    return EvaluationResult(results, chains, run_dir.path if run_dir else None)


def _commands_after_resume(stored: Mapping[str, Any], command: str | None) -> dict[str, Any]:
    """``command`` stays the one that started the run; each resume's own is added to
    ``resume_commands``, so results.json says how every chain of it was run."""
    resumed = list(stored.get("resume_commands", []))
    if command is not None:
        resumed.append(command)
    commands: dict[str, Any] = {"command": stored.get("command")}
    if resumed:
        commands["resume_commands"] = resumed
    return commands


def _note_videos_of_finished_jobs(plan: _Plan, video: int, records: Mapping[int, Any], run_dir: RunDirectory) -> None:
    """On resume, say which of the chains to film finished earlier: they are not run (or filmed) again."""
    to_film = [job for job in plan.jobs if job.video_name is not None]
    done = [job for job in to_film if job.index in records]
    if not done:
        return
    filmed = [job for job in done if (run_dir.videos_path / job.video_name).is_file()]
    first = f"the first {video}" + (" of each task" if isinstance(plan.protocol, SingleTaskProtocol) else "")
    note = (f"note: video={video}: {plan.protocol.describe(done)} of {first} finished before this resume "
            "and are not run again")
    if len(filmed) == len(done):
        note += f"; their videos are in {run_dir.videos_path}"
    else:
        note += f", so {len(done) - len(filmed)} of them will have no video (filmed earlier: {len(filmed)})"
    if len(done) < len(to_film):
        note += f"; the other {len(to_film) - len(done)} are filmed now"
    logger.warning(note)


def _check_stored_record(record: Mapping[str, Any], jobs: list[ChainJob], run_dir: RunDirectory) -> None:
    index = record.get("chain")
    if (not isinstance(index, int) or not 0 <= index < len(jobs) or record.get("tasks") != list(jobs[index].tasks)
            or record.get("episode") != jobs[index].episode):
        raise RunConfigError(
            f"{run_dir.chains_path} has a record for chain {index!r} with tasks {record.get('tasks')} "
            "that is not a chain of this run; the run directory is not this run's"
        )
