"""Running chains in one process: one at a time, or several in lockstep for a batching agent.

One chain, following CALVIN's protocol: reset the env once to the chain's start; for each of its
5 instructions reset the agent, snapshot the env's ``info``, then step up to ``ep_len`` times,
testing the subtask's success against the snapshot after every step. A success starts the next
instruction at once, from where the robot is; the first failure ends the chain.

Everything random in a chain derives from the run seed and the chain's seed key alone
(:class:`ChainSeeds`; the key is the chain index, or for the single-task protocol the task and
episode, :mod:`susie_bench.evaluation.single_task`), so a chain gives the same record in any
process, after a resume, and in any lockstep slot.
"""

from __future__ import annotations

import copy
import importlib
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np

from susie_bench.agents.base import InstructionRefused, is_batch_agent
from susie_bench.agents.registry import load_object
from susie_bench.envs import is_widowx_env
from susie_bench.envs.physics import PhysicsError
from susie_bench.evaluation import video as video_lib
from susie_bench.evaluation.plans import PlanClips
from susie_bench.evaluation.subgoals import SubgoalStrips

DEFAULT_TASK_SUITE = "susie_bench.tasks.calvin"
WIDOWX_TASK_SUITE = "susie_bench.tasks.widowx"  # the WidowX scenes' tasks and trials
CHAIN_SEED_RULE = (
    "np.random.SeedSequence([seed, chain]).spawn(4) -> start layout rng, env seed, agent seed, "
    "instruction-choice rng"
)


# -- task suites --------------------------------------------------------------------------------
def default_task_suite(env_id: str) -> str:
    """The task suite of an env: the WidowX scenes' own for their ids, else CALVIN's."""
    return WIDOWX_TASK_SUITE if is_widowx_env(env_id) else DEFAULT_TASK_SUITE


def load_task_suite(target: str) -> Any:
    """A module (``"susie_bench.tasks.calvin"``) or ``"module:object"`` providing ``TASKS``,
    ``TASKS_BY_NAME``, ``instructions(which)`` and ``initial_obs(state, scene, rng)``, plus what
    its protocols need: ``eval_sequences(n)`` for chains; for single tasks either
    ``initial_states()`` and ``is_valid_chain`` (CALVIN's feasible starts) or fixed trials
    (``trial_start(task, k)``, ``check_trial_tasks``, ``scene_tasks``, ``TRIALS_PER_TASK``,
    ``TRIAL_STEPS``; the WidowX suite). CALVIN's suite is the default, the hook exists for
    other task sets."""
    suite: ModuleType | Any = load_object(target) if ":" in target else importlib.import_module(target)
    missing = [
        name for name in ("TASKS", "TASKS_BY_NAME", "instructions", "initial_obs")
        if not hasattr(suite, name)
    ]
    if missing:
        raise ValueError(f"task suite {target!r} lacks {missing}")
    return suite


# -- what a chain needs -------------------------------------------------------------------------
@dataclass(frozen=True)
class ChainJob:
    index: int  # the job's place in the run (its record's "chain")
    start_state: Mapping[str, Any]  # symbolic start state
    tasks: tuple[str, ...]
    # What the chain's randomness derives from besides the run seed; None: the index alone.
    seed_key: tuple[int, ...] | None = None
    episode: int | None = None  # for single-task runs: the episode's number within its task
    video_name: str | None = None  # the file (in the run's video directory) to film it into
    subgoal_name: str | None = None  # the name stem of its subgoal pictures (in the run's subgoal directory)
    plan_name: str | None = None  # the name stem of its plan videos (in the run's plan directory)

    @property
    def seeds_from(self) -> tuple[int, ...]:
        return self.seed_key if self.seed_key is not None else (self.index,)


@dataclass(frozen=True)
class ChainSeeds:
    layout: np.random.SeedSequence  # block yaw and table-slot order of the physical start
    env: int
    agent: int
    instruction: np.random.SeedSequence  # which paraphrase, when a task has several

    @classmethod
    def derive(cls, seed: int, *key: int) -> ChainSeeds:
        """The seeds of chain ``key`` (its index; or the single-task protocol's longer key)."""
        layout, env, agent, instruction = np.random.SeedSequence([seed, *key]).spawn(4)
        return cls(layout, int(env.generate_state(1)[0]), int(agent.generate_state(1)[0]), instruction)


@dataclass(frozen=True)
class ChainSettings:
    """The run's settings as every process needs them (picklable)."""

    env_id: str
    scene: str
    obs_mode: str
    ep_len: int
    seed: int
    task_suite: str
    instructions: Mapping[str, Sequence[str]]  # task -> phrasings
    batch_size: int = 1  # lockstep slots, for batching agents
    video_dir: str | None = None
    video_chains: int = 0  # how many jobs are filmed (those with a video_name); >0 makes envs render
    subgoal_dir: str | None = None  # where the jobs with a subgoal_name draw their agent's subgoals
    plan_dir: str | None = None  # where the jobs with a plan_name film their agent's video plans


class _AgentFailure(Exception):
    """An agent method raised or returned something unusable."""

    def __init__(self, where: str, message: str, tb: str) -> None:
        super().__init__(message)
        self.where, self.message, self.traceback = where, message, tb


@dataclass
class _Chain:
    job: ChainJob
    slot: int
    seeds: ChainSeeds
    env: gym.Env
    instruction_rng: np.random.Generator
    obs: Any
    info: dict
    video: video_lib.ChainVideo | None
    subgoals: SubgoalStrips | None = None
    plans: PlanClips | None = None
    subtask: int = 0
    instruction: str = ""
    start_info: dict = field(default_factory=dict)
    steps: int = 0  # steps taken in the current subtask
    subtasks: list[dict] = field(default_factory=list)

    @property
    def task(self) -> str:
        return self.job.tasks[self.subtask]

    @property
    def caption(self) -> str:
        if self.job.episode is not None:  # a single-task episode
            return f"{self.task} #{self.job.episode}: {self.instruction}"
        return f"{self.subtask + 1}/{len(self.job.tasks)}: {self.instruction}"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


class ChainStepper:
    """Steps chains in this process with one agent; envs are made once per slot and reused."""

    def __init__(self, agent: Any, settings: ChainSettings) -> None:
        self.agent = agent
        self.settings = settings
        self.suite = load_task_suite(settings.task_suite)
        self.batched = is_batch_agent(agent)
        self.num_slots = settings.batch_size if self.batched else 1
        if self.batched:  # the lockstep size, for agents that compute on a fixed row count
            agent.batch_size = settings.batch_size
        self._envs: list[gym.Env | None] = [None] * self.num_slots

    def close(self) -> None:
        for env in self._envs:
            if env is not None:
                env.close()
        self._envs = [None] * self.num_slots

    def _env(self, slot: int) -> gym.Env:
        if self._envs[slot] is None:
            render_mode = "rgb_array" if self.settings.video_chains > 0 else None
            self._envs[slot] = gym.make(
                self.settings.env_id, obs_mode=self.settings.obs_mode, render_mode=render_mode
            )
        return self._envs[slot]

    # -- agent calls: every failure becomes an _AgentFailure ---------------------------------
    def _call_agent(self, where: str, *args: Any, **kwargs: Any) -> Any:
        try:
            return getattr(self.agent, where)(*args, **kwargs)
        except InstructionRefused:
            if where != "reset":
                raise _AgentFailure(where, "InstructionRefused outside reset()", traceback.format_exc()) from None
            raise
        except Exception as e:
            raise _AgentFailure(where, f"{type(e).__name__}: {e}", traceback.format_exc()) from e

    def _slot_kwargs(self, chain: _Chain) -> dict[str, int]:
        return {"slot": chain.slot} if self.batched else {}

    def _actions(self, active: Sequence[_Chain]) -> np.ndarray:
        action_shape = active[0].env.action_space.shape
        if self.batched:
            raw = self._call_agent("act_batch", [c.obs for c in active], [c.slot for c in active])
            expected = (len(active), *action_shape)
        else:
            raw = self._call_agent("act", active[0].obs)
            expected = action_shape
        actions = np.asarray(raw, dtype=np.float32)
        if actions.shape != expected or not np.isfinite(actions).all():
            where = "act_batch" if self.batched else "act"
            problem = f"shape {actions.shape}" if actions.shape != expected else "non-finite values"
            raise _AgentFailure(where, f"{where} returned {problem}; expected finite values of shape {expected}", "")
        for chain in active:
            for pictures, hook in ((chain.subgoals, "new_subgoal"), (chain.plans, "new_plan")):
                if pictures is not None:
                    made = self._call_agent(hook, **self._slot_kwargs(chain))
                    if made is not None:
                        pictures.add(chain.obs["rgb_static"], made, chain.steps)
        return actions if self.batched else actions[None]

    # -- one chain -------------------------------------------------------------------------------
    def _start(self, job: ChainJob, slot: int) -> _Chain | dict:
        """Reset the env to the chain's start and the agent to its first instruction; returns
        the chain, or its error record if the agent failed already."""
        seeds = ChainSeeds.derive(self.settings.seed, *job.seeds_from)
        env = self._env(slot)
        start = self.suite.initial_obs(job.start_state, self.settings.scene, np.random.default_rng(seeds.layout))
        obs, info = env.reset(seed=seeds.env, options=start)
        video = None
        if job.video_name is not None:
            video = video_lib.ChainVideo(Path(self.settings.video_dir) / job.video_name)
        chain = _Chain(job, slot, seeds, env, np.random.default_rng(seeds.instruction), obs, info, video)
        if job.subgoal_name is not None:
            chain.subgoals = SubgoalStrips(self.settings.subgoal_dir, job.subgoal_name)
        if job.plan_name is not None:
            chain.plans = PlanClips(self.settings.plan_dir, job.plan_name)
        try:
            if callable(getattr(self.agent, "attach", None)):  # privileged agents read the env
                self._call_agent("attach", env.unwrapped, **self._slot_kwargs(chain))
            if callable(getattr(self.agent, "seed", None)):
                self._call_agent("seed", seeds.agent, **self._slot_kwargs(chain))
            self._begin_subtask(chain)
        except _AgentFailure as failure:
            return self._agent_error(chain, failure)
        except InstructionRefused as refusal:
            return self._refused(chain, refusal)
        return chain

    def _begin_subtask(self, chain: _Chain) -> None:
        phrasings = self.settings.instructions[chain.task]
        chain.instruction = phrasings[int(chain.instruction_rng.integers(len(phrasings)))]
        chain.steps = 0
        chain.start_info = copy.deepcopy(chain.info)
        if chain.video is not None:
            chain.video.add(chain.env.render(), chain.caption, f"step 0/{self.settings.ep_len}")
        for pictures in (chain.subgoals, chain.plans):
            if pictures is not None:
                pictures.begin(chain.subtask, chain.task, chain.caption)
        self._call_agent("reset", chain.instruction, **self._slot_kwargs(chain))

    def _advance(self, chain: _Chain, action: np.ndarray) -> dict | None:
        """One step; returns the chain's record when this step ended it."""
        chain.steps += 1
        try:
            # terminated/truncated are ignored: the protocol's step budget is the harness's.
            chain.obs, _, _, _, chain.info = chain.env.step(action)
        except PhysicsError as e:  # the simulation blew up: the instruction failed, the chain ends
            chain.subtasks.append(self._subtask_result(chain, success=False))
            error = {"subtask": chain.subtask, "step": chain.steps, "message": f"{type(e).__name__}: {e}"}
            return self._finish(chain, "physics_error", error)
        success = bool(self.suite.TASKS_BY_NAME[chain.task].success(chain.start_info, chain.info))
        if chain.video is not None:
            self._film_step(chain, success)
        for pictures in (chain.subgoals, chain.plans):
            if pictures is not None:
                pictures.observe(chain.obs["rgb_static"], chain.steps)
                if success or chain.steps >= self.settings.ep_len:
                    pictures.end(f"success after {chain.steps} steps" if success else f"no success in {chain.steps} steps")
        if success:
            chain.subtasks.append(self._subtask_result(chain, success=True))
            chain.subtask += 1
            if chain.subtask == len(chain.job.tasks):
                return self._finish(chain, "ok")
            try:
                self._begin_subtask(chain)
            except _AgentFailure as failure:
                return self._agent_error(chain, failure)
            except InstructionRefused as refusal:
                return self._refused(chain, refusal)
        elif chain.steps >= self.settings.ep_len:
            chain.subtasks.append(self._subtask_result(chain, success=False))
            return self._finish(chain, "ok")
        return None

    def _film_step(self, chain: _Chain, success: bool) -> None:
        frame, ep_len = chain.env.render(), self.settings.ep_len
        if success:
            chain.video.add(frame, chain.caption, f"SUCCESS after {chain.steps} steps", video_lib.GREEN, video_lib.HOLD_FRAMES)
        elif chain.steps >= ep_len:
            chain.video.add(frame, chain.caption, f"FAILED: no success in {ep_len} steps", video_lib.RED, video_lib.HOLD_FRAMES)
        else:
            chain.video.add(frame, chain.caption, f"step {chain.steps}/{ep_len}")

    @staticmethod
    def _subtask_result(chain: _Chain, success: bool) -> dict:
        return {"task": chain.task, "instruction": chain.instruction, "success": success, "steps": chain.steps}

    def _finish(self, chain: _Chain, status: str, error: dict | None = None) -> dict:
        if chain.video is not None:
            chain.video.close()
        if chain.subgoals is not None:  # an instruction cut short (physics or agent error) keeps its strips
            chain.subgoals.end(f"ended: {status}")
        record = {
            "chain": chain.job.index,
            **({"episode": chain.job.episode} if chain.job.episode is not None else {}),
            "status": status,
            "tasks": list(chain.job.tasks),
            "start_state": _jsonable(chain.job.start_state),
            "env_seed": chain.seeds.env,
            "agent_seed": chain.seeds.agent,
            "num_successes": sum(s["success"] for s in chain.subtasks),
            "subtasks": chain.subtasks,
        }
        if error is not None:
            record["error"] = error
        return record

    def _refused(self, chain: _Chain, refusal: InstructionRefused) -> dict:
        """The agent declined the instruction: it failed, and the chain ends."""
        if chain.video is not None:
            chain.video.add(chain.env.render(), chain.caption, f"REFUSED: {refusal}", video_lib.RED, video_lib.HOLD_FRAMES)
        chain.subtasks.append({**self._subtask_result(chain, success=False), "refused": str(refusal)})
        return self._finish(chain, "ok")

    def _agent_error(self, chain: _Chain, failure: _AgentFailure) -> dict:
        error = {
            "where": failure.where,
            "subtask": chain.subtask,
            "task": chain.task,
            "instruction": chain.instruction,
            "step": chain.steps,
            "message": failure.message,
            "traceback": failure.traceback,
        }
        return self._finish(chain, "agent_error", error)

    # -- many chains -----------------------------------------------------------------------------
    def run(self, jobs: Iterable[ChainJob], should_stop: Callable[[], bool] | None = None) -> Iterator[dict]:
        """Yield each chain's record as it finishes. After an ``agent_error`` record nothing more
        is run (chains in flight are dropped: they were not finished)."""
        pending = deque(jobs)
        slots: list[_Chain | None] = [None] * self.num_slots
        try:
            while True:
                for slot in range(self.num_slots):
                    while slots[slot] is None and pending:
                        if should_stop is not None and should_stop():
                            return
                        started = self._start(pending.popleft(), slot)
                        if isinstance(started, dict):  # ended at once: refused, or the agent failed
                            yield started
                            if started["status"] == "agent_error":
                                return
                        else:
                            slots[slot] = started
                active = [c for c in slots if c is not None]
                if not active:
                    return
                try:
                    actions = self._actions(active)
                except _AgentFailure as failure:
                    for chain in active:
                        slots[chain.slot] = None
                        yield self._agent_error(chain, failure)
                    return
                for chain, action in zip(active, actions):
                    record = self._advance(chain, action)
                    if record is not None:
                        slots[chain.slot] = None
                        yield record
                        if record["status"] == "agent_error":
                            return
        finally:
            for chain in slots:
                if chain is not None and chain.video is not None:
                    chain.video.abort()
