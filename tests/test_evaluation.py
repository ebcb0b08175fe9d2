"""The evaluation harness: metric arithmetic, chain protocol, agent errors, resume, workers, lockstep.

Most tests run on a fake env and task suite (defined below, importable by worker processes as
``<this module>:...``) whose tasks succeed on a "press": a step with ``action[0]`` near 1. That
makes agents that succeed on chosen tasks trivial to write, and runs take milliseconds.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from susie_bench.agents import InstructionRefused
from susie_bench.agents.random_agent import RandomAgent
from susie_bench.envs.physics import PhysicsError
from susie_bench.evaluation import AgentError, RunConfigError, evaluate, summarize
from susie_bench.evaluation.rundir import CHAINS_FILE, RESULTS_FILE
from susie_bench.processes import threads_per_worker

# -- a fake CALVIN: env, task suite, agents --------------------------------------------------
FAKE_TASK_NAMES = (
    "open_drawer", "close_drawer", "move_slider_left", "move_slider_right",
    "turn_on_led", "turn_off_led", "lift_red_block_table", "stack_block",
)
PRESS_THRESHOLD = 0.9  # a step presses when action[0] + env noise (+-0.05) exceeds this


class FakeCalvinEnv(gym.Env):
    """Counts presses; ``robot_obs[0]`` is the number of steps since the last reset."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, scene: str = "D", obs_mode: str = "rgb", render_mode: str | None = None,
                 blow_up_at: int | None = None):
        self.scene, self.obs_mode, self.render_mode = scene, obs_mode, render_mode
        self.blow_up_at = blow_up_at
        # seconds per step, for tests that must kill a run in the middle
        self.step_delay = float(os.environ.get("FAKE_CALVIN_STEP_DELAY", "0"))
        self.observation_space = spaces.Dict({
            "robot_obs": spaces.Box(-np.inf, np.inf, (15,), np.float64),
            "scene_obs": spaces.Box(-np.inf, np.inf, (24,), np.float64),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (7,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._robot = np.asarray(options["robot_obs"], dtype=np.float64).copy()
        self._scene = np.asarray(options["scene_obs"], dtype=np.float64).copy()
        self._robot[0] = self._t = self._presses = 0
        return self._obs(), self._info()

    def step(self, action):
        if self.step_delay:
            time.sleep(self.step_delay)
        self._t += 1
        if self.blow_up_at is not None and self._t == self.blow_up_at:
            raise PhysicsError("fake blow-up")
        if action[0] + self.np_random.uniform(-0.05, 0.05) > PRESS_THRESHOLD:
            self._presses += 1
        self._robot[0] = self._t
        return self._obs(), 0.0, False, False, self._info()

    def render(self):
        frame = np.zeros((64, 64, 3), dtype=np.uint8)
        frame[:, : min(self._t, 64)] = (200, 120, 40)
        return frame

    def _obs(self):
        return {"robot_obs": self._robot.copy(), "scene_obs": self._scene.copy()}

    def _info(self):
        return {"presses": self._presses, "t": self._t}


for _env_name, _kwargs in (("FakeCalvin-v0", {}), ("FakeCalvinBlowUp-v0", {"blow_up_at": 3})):
    if _env_name not in gym.registry:
        gym.register(_env_name, entry_point=f"{__name__}:FakeCalvinEnv", kwargs={"scene": "D", **_kwargs})
FAKE_ENV = f"{__name__}:FakeCalvin-v0"
FAKE_ENV_BLOW_UP = f"{__name__}:FakeCalvinBlowUp-v0"


@dataclass(frozen=True)
class FakeTask:
    name: str
    category: int
    instructions_train: tuple[str, ...]
    instruction_eval: str

    def success(self, start_info: dict, info: dict) -> bool:
        return info["presses"] > start_info["presses"]


class FakeSuite:
    TASKS = tuple(
        FakeTask(name, i, (f"kindly {name}", f"now {name}", f"go {name}"), f"please {name}")
        for i, name in enumerate(FAKE_TASK_NAMES)
    )
    TASKS_BY_NAME = {task.name: task for task in TASKS}

    @staticmethod
    def instructions(which: str = "eval") -> dict[str, list[str]]:
        if which == "eval":
            return {t.name: [t.instruction_eval] for t in FakeSuite.TASKS}
        if which == "train":
            return {t.name: list(t.instructions_train) for t in FakeSuite.TASKS}
        return json.loads(Path(which).read_text())

    @staticmethod
    def eval_sequences(n: int = 1000):
        rng = np.random.RandomState(0)
        return [({"start": i % 3}, tuple(rng.choice(FAKE_TASK_NAMES, 5, replace=False))) for i in range(n)]

    @staticmethod
    def initial_obs(state, scene, rng: np.random.Generator):
        return {"robot_obs": rng.uniform(-1, 1, 15), "scene_obs": rng.uniform(-1, 1, 24)}


FAKE_SUITE = f"{__name__}:FakeSuite"


def task_of(instruction: str) -> str:
    return instruction.split()[-1]


class ScriptedAgent:
    """Presses on step ``delay`` of every instruction whose task is in ``succeed_on``."""

    obs_mode = "state"

    def __init__(self, succeed_on=(), delay: int = 2):
        self.succeed_on, self.delay = set(succeed_on), delay
        self.first_obs_t: list[tuple[str, float]] = []  # (task, env steps since reset) per instruction

    def reset(self, instruction: str) -> None:
        self.task, self.t = task_of(instruction), 0

    def act(self, obs):
        if self.t == 0:
            self.first_obs_t.append((self.task, float(obs["robot_obs"][0])))
        self.t += 1
        press = self.task in self.succeed_on and self.t == self.delay
        return np.array([1.0 if press else 0.0, 0, 0, 0, 0, 0, 0], dtype=np.float32)


class FailingAgent(ScriptedAgent):
    """Raises in ``where`` ("reset" or "act") on the task ``fail_on`` while ``armed``."""

    armed = True

    def __init__(self, fail_on: str, where: str = "act", **kwargs):
        super().__init__(**kwargs)
        self.fail_on, self.where = fail_on, where

    def reset(self, instruction: str) -> None:
        super().reset(instruction)
        if self.armed and self.where == "reset" and self.task == self.fail_on:
            raise RuntimeError("boom in reset")

    def act(self, obs):
        if self.armed and self.where == "act" and self.task == self.fail_on and self.t == 0:
            raise RuntimeError("boom in act")
        return super().act(obs)


class RefusingAgent(ScriptedAgent):
    """Declines ``refuse`` (from ``reset``, or wrongly from ``act``) with InstructionRefused."""

    def __init__(self, refuse: str, where: str = "reset", **kwargs):
        super().__init__(**kwargs)
        self.refuse, self.where = refuse, where

    def reset(self, instruction: str) -> None:
        super().reset(instruction)
        if self.where == "reset" and self.task == self.refuse:
            raise InstructionRefused(f"{self.refuse}: not from here")

    def act(self, obs):
        if self.where == "act" and self.task == self.refuse:
            raise InstructionRefused("too late to refuse")
        return super().act(obs)


class BadActionAgent(ScriptedAgent):
    def act(self, obs):
        return np.zeros(6, dtype=np.float32)


class BatchRandomAgent:
    """The random agent, batched: one generator per slot, so each chain draws what RandomAgent would."""

    obs_mode = "state"
    batch_size = 3

    def __init__(self):
        self.rngs: dict[int, np.random.Generator] = {}
        self.largest_batch = 0

    def seed(self, seed: int, slot: int = 0) -> None:
        self.rngs[slot] = np.random.default_rng(seed)

    def reset(self, instruction: str, slot: int = 0) -> None:
        pass

    def act(self, obs):
        return self.act_batch([obs], [0])[0]

    def act_batch(self, observations, slots):
        self.largest_batch = max(self.largest_batch, len(observations))
        return np.stack([self.rngs[s].uniform(-1.0, 1.0, size=7).astype(np.float32) for s in slots])


def fake_evaluate(agent, num_chains=6, ep_len=20, **kwargs):
    kwargs.setdefault("progress", False)
    return evaluate(agent, kwargs.pop("env_id", FAKE_ENV), num_chains, ep_len=ep_len,
                    task_suite=FAKE_SUITE, **kwargs)


def read_chains(out_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (out_dir / CHAINS_FILE).read_text().splitlines()]


def comparable(results: dict) -> dict:
    """results.json without what legitimately differs between runs (timing, worker count)."""
    return {k: v for k, v in results.items()
            if k not in ("started_at", "updated_at", "elapsed_s", "workers", "batch_size",
                          "threads_per_worker")}


# -- metric arithmetic -----------------------------------------------------------------------
def record(tasks, num_successes, status="ok"):
    attempted = tasks[: min(num_successes + 1, len(tasks))]
    subtasks = [{"task": t, "instruction": t, "success": i < num_successes, "steps": 1}
                for i, t in enumerate(attempted)]
    return {"chain": 0, "status": status, "tasks": list(tasks), "num_successes": num_successes, "subtasks": subtasks}


def test_summarize_arithmetic():
    tasks = ("a", "b", "c", "d", "e")
    records = [record(tasks, n) for n in (0, 1, 1, 3, 5)] + [record(tasks, 2, status="physics_error")]
    records.append(record(tasks, 4, status="agent_error"))  # never scored
    metrics = summarize(records)
    assert metrics["chain_sr"] == {"1": 5 / 6, "2": 3 / 6, "3": 2 / 6, "4": 1 / 6, "5": 1 / 6}
    assert metrics["avg_seq_len"] == pytest.approx((0 + 1 + 1 + 3 + 5 + 2) / 6)
    assert metrics["avg_seq_len"] == pytest.approx(sum(metrics["chain_sr"].values()))
    assert metrics["task_info"]["a"] == {"success": 5, "total": 6}
    assert metrics["task_info"]["b"] == {"success": 3, "total": 5}
    assert metrics["task_info"]["e"] == {"success": 1, "total": 1}
    assert metrics["num_chains_scored"] == 6 and metrics["num_physics_errors"] == 1
    assert summarize([])["avg_seq_len"] is None


def test_intervals_cover_the_estimates_and_narrow_with_more_chains():
    from susie_bench.evaluation.metrics import intervals

    tasks = ("a", "b", "c", "d", "e")
    records = [record(tasks, n) for n in (0, 1, 1, 3, 5)] + [record(tasks, 4, status="agent_error")]
    ci, metrics = intervals(records), summarize(records)
    low, high = ci["avg_seq_len"]
    assert low < metrics["avg_seq_len"] < high and 0 <= low and high <= 5
    for i, rate in metrics["chain_sr"].items():
        assert ci["chain_sr"][i][0] <= rate <= ci["chain_sr"][i][1]
    # Wilson's interval of 1 success in 2 trials at 95%: 0.0945 .. 0.9055
    assert intervals([record(tasks, 1), record(tasks, 0)])["chain_sr"]["1"] == pytest.approx((0.0945, 0.9055), abs=1e-4)
    wide, narrow = (intervals(records * k)["avg_seq_len"] for k in (1, 20))
    assert narrow[1] - narrow[0] < (wide[1] - wide[0]) / 3
    assert intervals(records) == ci  # seeded
    assert intervals([])["avg_seq_len"] is None


def test_scripted_agent_succeeds_on_chosen_tasks(tmp_path):
    succeed_on = {"open_drawer", "turn_on_led", "move_slider_left", "stack_block", "close_drawer"}
    delay, ep_len, n = 3, 10, 12
    agent = ScriptedAgent(succeed_on, delay=delay)
    result = fake_evaluate(agent, num_chains=n, ep_len=ep_len, out_dir=tmp_path / "run")

    expected_lengths, expected_info = [], {}
    for _, tasks in FakeSuite.eval_sequences(n):
        length = next((i for i, t in enumerate(tasks) if t not in succeed_on), len(tasks))
        expected_lengths.append(length)
        for i, task in enumerate(tasks[: length + 1]):
            info = expected_info.setdefault(task, {"success": 0, "total": 0})
            info["total"] += 1
            info["success"] += i < length
    assert 0 < sum(expected_lengths) < 5 * n, "the chosen tasks should give a mix of lengths"
    assert result.chain_sr == {str(i): sum(l >= i for l in expected_lengths) / n for i in range(1, 6)}
    assert result.avg_seq_len == pytest.approx(np.mean(expected_lengths))
    assert result.results["task_info"] == dict(sorted(expected_info.items()))
    for chain in result.chains:
        for subtask in chain["subtasks"]:
            assert subtask["steps"] == (delay if subtask["success"] else ep_len)
            assert subtask["instruction"] == f"please {subtask['task']}"

    # The next instruction starts right after a success, without an env reset.
    first_t = iter(agent.first_obs_t)
    for chain in result.chains:
        elapsed = 0
        for subtask in chain["subtasks"]:
            assert next(first_t) == (subtask["task"], elapsed)
            elapsed += subtask["steps"]

    results = json.loads((tmp_path / "run" / RESULTS_FILE).read_text())
    assert results["complete"] is True
    assert results["chain_sr"] == result.chain_sr and results["avg_seq_len"] == result.avg_seq_len
    for key in ("agent", "env", "seed", "ep_len", "num_chains", "instructions", "versions", "git_revision"):
        assert key in results
    assert results["ep_len"] == ep_len and results["instructions"]["set"] == "eval"
    assert [c["chain"] for c in read_chains(tmp_path / "run")] == list(range(n))


def test_train_instructions_are_drawn_per_chain():
    result = fake_evaluate(ScriptedAgent(FAKE_TASK_NAMES, delay=1), num_chains=8, instructions="train")
    instructions = {s["instruction"] for c in result.chains for s in c["subtasks"]}
    assert {i.split()[0] for i in instructions} == {"kindly", "now", "go"}
    again = fake_evaluate(ScriptedAgent(FAKE_TASK_NAMES, delay=1), num_chains=8, instructions="train")
    assert again.chains == result.chains


def test_instruction_file(tmp_path):
    path = tmp_path / "my_instructions.json"
    path.write_text(json.dumps({name: [f"would you {name}"] for name in FAKE_TASK_NAMES}))
    result = fake_evaluate(ScriptedAgent(FAKE_TASK_NAMES, delay=1), num_chains=2, instructions=str(path))
    assert result.results["instructions"]["set"] == "file:my_instructions.json"
    assert all(s["instruction"].startswith("would you ") for c in result.chains for s in c["subtasks"])
    path.write_text(json.dumps({"open_drawer": ["open it"]}))
    with pytest.raises(RunConfigError, match="no phrasing for task"):
        fake_evaluate("random", num_chains=2, instructions=str(path))


def test_physics_error_ends_the_chain_as_a_failure():
    result = fake_evaluate(ScriptedAgent(FAKE_TASK_NAMES, delay=1), num_chains=2, env_id=FAKE_ENV_BLOW_UP)
    for chain in result.chains:
        assert chain["status"] == "physics_error"
        assert [s["success"] for s in chain["subtasks"]] == [True, True, False]
        assert chain["error"]["step"] == 1 and "fake blow-up" in chain["error"]["message"]
    assert result.results["num_physics_errors"] == 2 and result.results["complete"]


# -- agent errors ------------------------------------------------------------------------------
@pytest.mark.parametrize("where", ["act", "reset"])
def test_agent_error_is_reported_not_counted(tmp_path, where):
    out = tmp_path / "run"
    sequences = FakeSuite.eval_sequences(6)
    # the first chain that reaches close_drawer when every task succeeds
    chain, subtask = next((c, tasks.index("close_drawer")) for c, (_, tasks) in enumerate(sequences) if "close_drawer" in tasks)
    agent = FailingAgent("close_drawer", where=where, succeed_on=FAKE_TASK_NAMES, delay=1)
    with pytest.raises(AgentError) as excinfo:
        fake_evaluate(agent, num_chains=6, out_dir=out)
    message = str(excinfo.value)
    assert f"chain {chain}, instruction {subtask + 1}/5" in message
    assert "please close_drawer" in message and f"boom in {where}" in message and "Traceback" in message

    last = read_chains(out)[-1]
    assert last["status"] == "agent_error" and last["chain"] == chain
    assert last["error"]["where"] == where and last["error"]["task"] == "close_drawer"
    assert "close_drawer" not in [s["task"] for s in last["subtasks"]], "the failed instruction is not scored"
    results = json.loads((out / RESULTS_FILE).read_text())
    assert results["complete"] is False and results["agent_error"]["chain"] == chain
    assert results["num_chains_scored"] == chain


def test_agent_error_chain_is_redone_on_resume(tmp_path, monkeypatch):
    out = tmp_path / "run"
    agent = FailingAgent("close_drawer", succeed_on=FAKE_TASK_NAMES, delay=1)
    with pytest.raises(AgentError):
        fake_evaluate(agent, num_chains=6, out_dir=out)
    monkeypatch.setattr(FailingAgent, "armed", False)  # "fix the agent"
    resumed = fake_evaluate(FailingAgent("close_drawer", succeed_on=FAKE_TASK_NAMES, delay=1),
                            num_chains=6, out_dir=out, resume=True)
    assert resumed.results["complete"] and resumed.avg_seq_len == 5.0
    assert [c["chain"] for c in read_chains(out)] == list(range(6))
    assert "agent_error" not in json.loads((out / RESULTS_FILE).read_text())


def test_refused_instruction_fails_and_the_run_goes_on(tmp_path):
    out = tmp_path / "run"
    agent = RefusingAgent("close_drawer", succeed_on=FAKE_TASK_NAMES, delay=1)
    result = fake_evaluate(agent, num_chains=6, out_dir=out)
    assert result.results["complete"] and result.results["num_chains_scored"] == 6
    refused = 0
    for chain in read_chains(out):
        assert chain["status"] == "ok"
        tasks = [s["task"] for s in chain["subtasks"]]
        if "close_drawer" in chain["tasks"]:
            assert tasks == chain["tasks"][: chain["tasks"].index("close_drawer") + 1]
            assert chain["subtasks"][-1]["success"] is False
            assert chain["subtasks"][-1]["refused"] == "close_drawer: not from here"
            refused += 1
        else:
            assert all(s["success"] and "refused" not in s for s in chain["subtasks"])
    assert result.results["num_refused"] == refused > 0


def test_refusing_outside_reset_is_an_agent_error():
    agent = RefusingAgent("close_drawer", where="act", succeed_on=FAKE_TASK_NAMES, delay=1)
    with pytest.raises(AgentError, match="InstructionRefused outside reset"):
        fake_evaluate(agent, num_chains=6)


def test_bad_action_shape_is_an_agent_error():
    with pytest.raises(AgentError, match=r"act returned shape \(6,\); expected finite values of shape \(7,\)"):
        fake_evaluate(BadActionAgent(), num_chains=1)


# -- resume ------------------------------------------------------------------------------------
def test_resume_gives_the_uninterrupted_numbers(tmp_path, monkeypatch):
    reference = fake_evaluate("random", num_chains=8, out_dir=tmp_path / "reference")

    # Interrupt the same agent (as by Ctrl-C) when its 4th chain starts.
    started, real_seed = [], RandomAgent.seed

    def seed_then_interrupt(self, seed):
        if len(started) == 3:
            raise KeyboardInterrupt
        started.append(seed)
        real_seed(self, seed)

    out = tmp_path / "run"
    monkeypatch.setattr(RandomAgent, "seed", seed_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        fake_evaluate("random", num_chains=8, out_dir=out)
    monkeypatch.undo()
    assert json.loads((out / RESULTS_FILE).read_text())["complete"] is False
    assert len(read_chains(out)) == 3
    with open(out / CHAINS_FILE, "a") as f:
        f.write('{"chain": 3, "status": "o')  # a kill in the middle of writing a line

    resumed = fake_evaluate("random", num_chains=8, out_dir=out, resume=True)
    assert resumed.chains == reference.chains
    assert comparable(resumed.results) == comparable(reference.results)
    assert (out / CHAINS_FILE).read_text() == (tmp_path / "reference" / CHAINS_FILE).read_text()


def test_out_dir_rules(tmp_path):
    out = tmp_path / "run"
    fake_evaluate("random", num_chains=2, out_dir=out)
    with pytest.raises(RunConfigError, match="not empty.*--resume"):
        fake_evaluate("random", num_chains=2, out_dir=out)
    with pytest.raises(RunConfigError, match="ep_len: stored 20, now 30"):
        fake_evaluate("random", num_chains=2, ep_len=30, out_dir=out, resume=True)
    with pytest.raises(RunConfigError, match="num_chains"):
        fake_evaluate("random", num_chains=3, out_dir=out, resume=True)
    # resuming a complete run changes nothing
    before = json.loads((out / RESULTS_FILE).read_text())
    again = fake_evaluate("random", num_chains=2, out_dir=out, resume=True)
    assert comparable(again.results) == comparable(before)


def test_resume_warns_when_the_sources_changed(tmp_path, monkeypatch, caplog):
    from susie_bench.evaluation import harness

    out = tmp_path / "run"
    fake_evaluate("random", num_chains=2, out_dir=out)
    fake_evaluate("random", num_chains=2, out_dir=out, resume=True)
    assert "sources changed" not in caplog.text
    monkeypatch.setattr(harness, "source_fingerprint", lambda: "edited")
    fake_evaluate("random", num_chains=2, out_dir=out, resume=True)
    assert "sources changed since this run started" in caplog.text


def test_bad_settings_are_clear_errors(tmp_path):
    with pytest.raises(RunConfigError, match="unknown agent 'nope'"):
        fake_evaluate("nope")
    with pytest.raises(RunConfigError, match="unknown env 'calvin-E'"):
        fake_evaluate("random", env_id="calvin-E")
    with pytest.raises(RunConfigError, match="does not take these arguments"):
        fake_evaluate("random", agent_kwargs={"temperature": 1.0})
    with pytest.raises(RunConfigError, match="ep_len must be an integer >= 1"):
        fake_evaluate("random", ep_len=0)
    with pytest.raises(RunConfigError, match="act_batch"):
        fake_evaluate("random", batch_size=4)
    with pytest.raises(RunConfigError, match="videos need an output directory"):
        fake_evaluate("random", video=1)


def test_an_options_object_and_keywords_are_the_same_run(tmp_path):
    import dataclasses

    from susie_bench.evaluation import EvalOptions

    keywords = fake_evaluate("random", num_chains=3, seed=5, out_dir=tmp_path / "kw", video=1)
    options = EvalOptions(seed=5, out_dir=tmp_path / "opt", video=1, task_suite=FAKE_SUITE, progress=False)
    given = evaluate("random", FAKE_ENV, 3, ep_len=20, options=options)
    assert given.chains == keywords.chains and comparable(given.results) == comparable(keywords.results)
    assert (tmp_path / "opt" / "videos" / "chain_0000.mp4").is_file()
    # a keyword wins over the options' field; the options object itself stays as it was
    reseeded = evaluate("random", FAKE_ENV, 3, ep_len=20, options=options, seed=6, out_dir=None, video=0)
    assert reseeded.results["seed"] == 6 and options.seed == 5
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.seed = 1
    with pytest.raises(TypeError, match="'sed'"):
        fake_evaluate("random", sed=5)
    with pytest.raises(TypeError, match="EvalOptions"):
        evaluate("random", FAKE_ENV, 3, options={"seed": 5})


# -- workers and lockstep ----------------------------------------------------------------------
def test_workers_2_equal_workers_1(tmp_path):
    one = fake_evaluate("random", num_chains=9, out_dir=tmp_path / "w1", workers=1)
    two = fake_evaluate("random", num_chains=9, out_dir=tmp_path / "w2", workers=2)
    assert 0 < one.avg_seq_len < 5, "the random agent should give a mix of lengths on the fake env"
    assert two.chains == one.chains
    assert comparable(two.results) == comparable(one.results)
    assert (tmp_path / "w2" / CHAINS_FILE).read_text() == (tmp_path / "w1" / CHAINS_FILE).read_text()
    # each worker got its share of the cores
    assert two.results["threads_per_worker"] == threads_per_worker(2)
    assert one.results["threads_per_worker"] == threads_per_worker(1)


def test_a_run_in_this_process_leaves_its_thread_settings_as_they_were(monkeypatch):
    from susie_bench.processes import THREAD_VARIABLES

    monkeypatch.setenv("OMP_NUM_THREADS", "7")
    monkeypatch.delenv("LP_NUM_THREADS", raising=False)
    before = {variable: os.environ.get(variable) for variable in THREAD_VARIABLES}
    fake_evaluate("random", num_chains=2, threads=1)
    assert {variable: os.environ.get(variable) for variable in THREAD_VARIABLES} == before


def test_resume_keeps_the_threads_per_worker_of_the_run(tmp_path):
    out = tmp_path / "run"
    fake_evaluate("random", num_chains=3, out_dir=out, workers=2, threads=3)
    resumed = fake_evaluate("random", num_chains=3, out_dir=out, workers=1, resume=True)  # not told: kept
    assert resumed.results["threads_per_worker"] == 3
    with pytest.raises(RunConfigError, match="threads_per_worker: stored 3, now 1"):
        fake_evaluate("random", num_chains=3, out_dir=out, resume=True, threads=1)


def test_agent_instance_is_sent_to_workers():
    agent = ScriptedAgent({"open_drawer", "turn_on_led", "stack_block"}, delay=2)
    assert fake_evaluate(agent, num_chains=5, workers=2).chains == fake_evaluate(agent, num_chains=5).chains
    with pytest.raises(RunConfigError, match="cannot be pickled"):
        unpicklable = ScriptedAgent()
        unpicklable.callback = lambda: None
        fake_evaluate(unpicklable, workers=2)


def test_lockstep_batch_agent_equals_sequential():
    sequential = fake_evaluate("random", num_chains=7)
    agent = BatchRandomAgent()
    lockstep = fake_evaluate(agent, num_chains=7)
    assert agent.largest_batch == 3
    assert lockstep.chains == sequential.chains
    assert lockstep.results["batch_size"] == 3
    # The harness tells the agent the run's lockstep size (policy agents pad their calls to it).
    agent = BatchRandomAgent()
    assert fake_evaluate(agent, num_chains=7, batch_size=2).chains == sequential.chains
    assert agent.batch_size == 2 and agent.largest_batch == 2


def test_videos_of_the_first_chains(tmp_path):
    out = tmp_path / "run"
    result = fake_evaluate(ScriptedAgent({"open_drawer"}, delay=2), num_chains=3, ep_len=5, out_dir=out, video=2)
    videos = sorted((out / "videos").iterdir())
    assert [v.name for v in videos] == ["chain_0000.mp4", "chain_0001.mp4"]
    for video, chain in zip(videos, result.chains):
        capture = cv2.VideoCapture(str(video))
        ok, frame = capture.read()
        assert ok and frame.shape == (44 + 448, 448, 3)
        steps = sum(s["steps"] for s in chain["subtasks"])
        frames = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        # one frame per instruction start and per step; each success or failure held 15 frames
        assert frames == len(chain["subtasks"]) + steps + 14 * len(chain["subtasks"])


# -- the real env ------------------------------------------------------------------------------
def require_calvin_suite():
    suite = pytest.importorskip("susie_bench.tasks.calvin")
    missing = [name for name in ("TASKS", "TASKS_BY_NAME", "instructions", "eval_sequences", "initial_obs")
               if not hasattr(suite, name)]
    if missing:
        pytest.skip(f"susie_bench.tasks.calvin does not provide {missing} yet")
    return suite


def test_random_agent_end_to_end_on_calvin_d(tmp_path):
    require_calvin_suite()
    out = tmp_path / "run"
    result = evaluate("random", "calvin-D", num_chains=3, ep_len=4, out_dir=out, progress=False)
    assert result.results["complete"] and result.results["env"] == "susie_bench/CalvinD-v0"
    assert result.results["obs_mode"] == "state"
    assert len(read_chains(out)) == 3
    for chain in result.chains:
        assert chain["status"] == "ok" and len(chain["tasks"]) == 5
        assert chain["subtasks"][-1]["steps"] == 4 or chain["num_successes"] == 5
    two = evaluate("random", "calvin-D", num_chains=3, ep_len=4, workers=2, progress=False)
    assert two.chains == result.chains
