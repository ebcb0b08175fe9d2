"""The evaluation protocols: which chains a run steps, and how its records become results.

Both protocols run on the same machinery (:class:`~susie_bench.evaluation.chain_runner.ChainStepper`,
the backends, the run directory); a protocol only decides the jobs and the summary.

* ``chains`` (:class:`ChainedProtocol`, the default): CALVIN's long-horizon evaluation, its
  ``num_chains`` chains of five instructions.
* ``single-task`` (:class:`SingleTaskProtocol`): SuSIE's Table 3. Each task of ``tasks`` is
  tried in ``episodes`` episodes, each a chain of length one: a start state from which the task
  is feasible, one instruction, ``ep_len`` steps, success by the task's test. Episode ``k`` of a
  task starts from a state fixed by (run seed, task, k) alone, never by the agent or the other
  tasks of the run, so every agent meets the same starts and a task's episodes are the same in
  any run that includes it. With ``fixed_trials`` (the WidowX scenes' real-world protocol,
  SuSIE's Tables 2-4) episode ``k`` is the suite's trial ``k``, a placement fixed by (task, k)
  alone, whatever the run seed.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from susie_bench.evaluation.chain_runner import CHAIN_SEED_RULE, ChainJob
from susie_bench.evaluation.metrics import format_rates, format_task_rates, summarize, summarize_single_task
from susie_bench.evaluation.rundir import RESUME_KEYS

PROTOCOLS = ("chains", "single-task")
# Table 3 of the SuSIE paper (CALVIN part): slider, lightbulb, drawer, LED, as CALVIN names them.
TABLE_3_TASKS = ("move_slider_left", "turn_on_lightbulb", "open_drawer", "turn_on_led")
SINGLE_TASK_EP_LEN = 144  # the paper's step budget per Table 3 episode
CHAINED_EP_LEN = 360  # CALVIN's (and SuSIE's) budget per instruction of a chain

# SeedSequence streams of a single-task episode; chain keys are one integer long, so neither
# stream can repeat a chain's seeds.
_EPISODE_STREAM = 1  # the episode's layout, env, agent and instruction seeds
_START_STREAM = 2  # which feasible start state it gets
_EPISODE_SEEDS_RULE = (
    "np.random.SeedSequence([seed, 1, task_key, episode]).spawn(4) -> start layout rng, env seed, agent seed, "
    "instruction-choice rng"
)
SINGLE_TASK_SEED_RULE = (
    "task_key = int.from_bytes(sha256(task name)[:4], 'little'); the start state is "
    "np.random.default_rng(np.random.SeedSequence([seed, 2, task_key, episode])).integers(n) of the task's "
    f"n feasible start states (in CALVIN's order); {_EPISODE_SEEDS_RULE}"
)
FIXED_TRIALS_SEED_RULE = (
    "task_key = int.from_bytes(sha256(task name)[:4], 'little'); the start is the task suite's trial_start(task, "
    f"episode), fixed by (task, episode) alone whatever the seed; {_EPISODE_SEEDS_RULE}"
)


def _ranges(indices: Sequence[int]) -> str:
    """[0, 1, 2, 5] -> '0-2, 5'."""
    parts, start = [], indices[0]
    for previous, current in zip(indices, [*indices[1:], None]):
        if current is None or current != previous + 1:
            parts.append(f"{start}-{previous}" if previous > start else f"{start}")
            start = current
    return ", ".join(parts)


@dataclass(frozen=True)
class ChainedProtocol:
    """CALVIN's long-horizon evaluation: ``num_chains`` of its chains of five instructions."""

    num_chains: int
    name: ClassVar[str] = "chains"
    unit: ClassVar[str] = "chain"
    default_ep_len: ClassVar[int] = CHAINED_EP_LEN
    seed_rules: ClassVar[Mapping[str, str]] = {"per_chain": CHAIN_SEED_RULE}
    resume_keys: ClassVar[tuple[str, ...]] = RESUME_KEYS  # what must match for --resume

    @property
    def num_jobs(self) -> int:
        return self.num_chains

    def check(self, video: int) -> None:
        _check_count("num_chains", self.num_chains)
        if video > self.num_chains:
            raise ValueError(f"video={video} asks to film more chains than the run has ({self.num_chains})")

    def settings(self) -> dict[str, Any]:
        return {"protocol": self.name, "num_chains": self.num_chains}

    def jobs(self, suite: Any, phrasings: Mapping[str, list[str]], seed: int, video: int, scene: str) -> list[ChainJob]:
        if not hasattr(suite, "eval_sequences"):
            raise ValueError(
                f"the task suite {getattr(suite, '__name__', suite)!r} has no chained evaluation (no eval_sequences); "
                "run it with the single-task protocol (--protocol single-task)"
            )
        sequences = suite.eval_sequences(self.num_chains)
        if len(sequences) != self.num_chains:
            raise ValueError(f"the task suite gave {len(sequences)} chains, {self.num_chains} asked for")
        jobs = [
            ChainJob(i, state, tuple(tasks), video_name=f"chain_{i:04d}.mp4" if i < video else None)
            for i, (state, tasks) in enumerate(sequences)
        ]
        for task in {t for job in jobs for t in job.tasks}:
            if task not in suite.TASKS_BY_NAME:
                raise ValueError(f"chain task {task!r} is not a task of the suite")
            if task not in phrasings:
                raise ValueError(f"the instruction set has no phrasing for task {task!r}")
        return jobs

    def summarize(self, records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
        return summarize(records)

    def progress(self, records: Iterable[Mapping[str, Any]]) -> str:
        return format_rates(summarize(records)["chain_sr"])

    def describe(self, jobs: Sequence[ChainJob]) -> str:
        """'chain 3' or 'chains 0-2, 5', for messages about these jobs."""
        indices = [job.index for job in jobs]
        return f"chain {indices[0]}" if len(indices) == 1 else f"chains {_ranges(indices)}"


@dataclass(frozen=True)
class SingleTaskProtocol:
    """SuSIE's Table 3: ``episodes`` single-instruction episodes of each task in ``tasks``;
    with ``fixed_trials``, episode ``k`` of a task starts from the suite's trial ``k``."""

    tasks: tuple[str, ...]
    episodes: int
    fixed_trials: bool = False
    name: ClassVar[str] = "single-task"
    unit: ClassVar[str] = "episode"
    default_ep_len: ClassVar[int] = SINGLE_TASK_EP_LEN
    resume_keys: ClassVar[tuple[str, ...]] = (
        "protocol", "agent", "env", "seed", "ep_len", "tasks", "episodes_per_task", "instructions", "task_suite",
        "obs_mode", "agent_checkpoints", "threads_per_worker",
    )

    @property
    def seed_rules(self) -> Mapping[str, str]:
        return {"per_episode": FIXED_TRIALS_SEED_RULE if self.fixed_trials else SINGLE_TASK_SEED_RULE}

    @property
    def num_jobs(self) -> int:
        return len(self.tasks) * self.episodes

    def check(self, video: int) -> None:
        _check_count("episodes", self.episodes)
        if not self.tasks:
            raise ValueError("the single-task protocol needs at least one task")
        repeated = sorted({task for task in self.tasks if self.tasks.count(task) > 1})
        if repeated:
            raise ValueError(f"tasks are listed more than once: {', '.join(repeated)}")
        if video > self.episodes:
            raise ValueError(f"video={video} asks to film more episodes per task than the run has ({self.episodes})")

    def settings(self) -> dict[str, Any]:
        settings = {"protocol": self.name, "tasks": list(self.tasks), "episodes_per_task": self.episodes,
                    "num_episodes": self.num_jobs}
        if self.fixed_trials:
            settings["fixed_trials"] = True
        return settings

    def jobs(self, suite: Any, phrasings: Mapping[str, list[str]], seed: int, video: int, scene: str) -> list[ChainJob]:
        if self.fixed_trials:
            missing = [name for name in ("trial_start", "check_trial_tasks") if not hasattr(suite, name)]
            if missing:
                raise ValueError(f"fixed trials need a task suite with {missing}")
            suite.check_trial_tasks(self.tasks, scene)

            def start(task: str, episode: int) -> dict[str, Any]:
                return suite.trial_start(task, episode)
        else:
            check_single_tasks(suite, self.tasks)
            starts = {task: feasible_starts(suite, task) for task in self.tasks}

            def start(task: str, episode: int) -> dict[str, Any]:
                return choose_start(starts[task], seed, task, episode)
        for task in self.tasks:
            if task not in phrasings:
                raise ValueError(f"the instruction set has no phrasing for task {task!r}")
        # Episode-major order: a partial run has (nearly) as many episodes of every task.
        return [
            ChainJob(
                index=episode * len(self.tasks) + t,
                start_state=start(task, episode),
                tasks=(task,),
                seed_key=episode_seed_key(task, episode),
                episode=episode,
                video_name=f"{task}_{episode:04d}.mp4" if episode < video else None,
            )
            for episode in range(self.episodes)
            for t, task in enumerate(self.tasks)
        ]

    def summarize(self, records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
        return summarize_single_task(records, self.tasks)

    def progress(self, records: Iterable[Mapping[str, Any]]) -> str:
        return format_task_rates(summarize_single_task(records, self.tasks)["success_rates"])

    def describe(self, jobs: Sequence[ChainJob]) -> str:
        """'open_drawer episodes 0-1; turn_on_led episode 0', for messages about these jobs."""
        parts = []
        for task in self.tasks:
            episodes = [job.episode for job in jobs if job.tasks == (task,)]
            if episodes:
                parts.append(f"{task} episode {episodes[0]}" if len(episodes) == 1
                             else f"{task} episodes {_ranges(episodes)}")
        return "; ".join(parts)


def _check_count(name: str, value: object) -> None:
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


# -- single-task starts ----------------------------------------------------------------------------
def task_key(task: str) -> int:
    """A task's number in the episode seeds: from its name, so that it does not depend on where
    the task stands in ``--tasks`` (``hash()`` would differ between processes)."""
    return int.from_bytes(hashlib.sha256(task.encode("utf-8")).digest()[:4], "little")


def episode_seed_key(task: str, episode: int) -> tuple[int, ...]:
    return (_EPISODE_STREAM, task_key(task), episode)


def feasible_starts(suite: Any, task: str) -> list[dict[str, Any]]:
    """The suite's start states (CALVIN's 192, in its order) from which ``task`` is a valid chain
    of length one: the chain sampler's own test, so exactly one of the task's rules applies."""
    return [dict(state) for state in suite.initial_states() if suite.is_valid_chain(state, (task,))]


def choose_start(starts: Sequence[Mapping[str, Any]], seed: int, task: str, episode: int) -> dict[str, Any]:
    rng = np.random.default_rng(np.random.SeedSequence([seed, _START_STREAM, task_key(task), episode]))
    return dict(starts[int(rng.integers(len(starts)))])


def single_task_names(suite: Any) -> list[str]:
    """The suite's tasks that the single-task protocol can run (feasible from some start state),
    in the suite's order; CALVIN's 7 that need another task done first are not among them."""
    return [task.name for task in suite.TASKS if feasible_starts(suite, task.name)]


def check_single_tasks(suite: Any, tasks: Sequence[str]) -> None:
    """ValueError listing the valid names when a task is unknown or feasible from no start."""
    missing = [name for name in ("initial_states", "is_valid_chain") if not hasattr(suite, name)]
    if missing:
        raise ValueError(f"the single-task protocol needs a task suite with {missing}")
    unknown = [task for task in tasks if task not in suite.TASKS_BY_NAME]
    infeasible = [task for task in tasks if task not in unknown and not feasible_starts(suite, task)]
    if not unknown and not infeasible:
        return
    problems = []
    if unknown:
        problems.append(f"unknown task{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}")
    if infeasible:
        problems.append(f"{', '.join(map(repr, infeasible))} cannot start a single-task episode "
                        "(no start state allows it: it needs another task done first)")
    raise ValueError(f"{'; '.join(problems)}. Valid tasks: {', '.join(single_task_names(suite))}")
