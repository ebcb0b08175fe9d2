"""``--protocol single-task`` (SuSIE's Table 3): starts fixed by (seed, task, episode), per-task
results, resume, workers and lockstep, the Table 3 rendering and the CLI's errors.

Everything runs on the real scene D with small budgets: the scripted expert needs 12-29 steps
for the four Table 3 tasks, the random agent only a few steps per episode to test the plumbing.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the fakes live in test_evaluation
import test_evaluation as fakes  # noqa: E402

from susie_bench.agents.random_agent import RandomAgent  # noqa: E402
from susie_bench.experts.calvin import ScriptedAgent  # noqa: E402
from susie_bench.cli import main  # noqa: E402
from susie_bench.evaluation import TABLE_3_TASKS, RunConfigError, evaluate_single_task  # noqa: E402
from susie_bench.evaluation.protocols import (  # noqa: E402
    SingleTaskProtocol,
    choose_start,
    feasible_starts,
    single_task_names,
)
from susie_bench.evaluation.rundir import CHAINS_FILE, RESULTS_FILE  # noqa: E402
from susie_bench.tasks import calvin  # noqa: E402
from susie_bench.tasks.calvin.language import task_from_instruction  # noqa: E402

ENV = "calvin-D"


def run_single_task(agent, episodes=2, ep_len=3, **kwargs):
    kwargs.setdefault("progress", False)
    return evaluate_single_task(agent, ENV, episodes, ep_len=ep_len, **kwargs)


def by_task_and_episode(chains: list[dict]) -> dict[tuple[str, int], dict]:
    return {(chain["tasks"][0], chain["episode"]): chain for chain in chains}


# -- agents that show what they were given ---------------------------------------------------
class RecordingRandomAgent(RandomAgent):
    """The random agent, noting the simulator state of every start it is attached to."""

    def __init__(self) -> None:
        super().__init__()
        self.starts: list[np.ndarray] = []

    def attach(self, env) -> None:
        self.starts.append(env.data.qpos.copy())


class RecordingScriptedAgent(ScriptedAgent):
    """The scripted expert, noting the simulator state of every start it is attached to."""

    def __init__(self) -> None:
        super().__init__()
        self.starts: list[np.ndarray] = []

    def attach(self, env) -> None:
        self.starts.append(env.data.qpos.copy())
        super().attach(env)


class IdleOnTasksAgent(ScriptedAgent):
    """The scripted expert, except that it holds still on the tasks in ``idle_on``."""

    def __init__(self, idle_on=()) -> None:
        super().__init__()
        self.idle_on, self.idle = set(idle_on), False

    def reset(self, instruction: str) -> None:
        self.idle = task_from_instruction(instruction) in self.idle_on
        if not self.idle:
            super().reset(instruction)

    def act(self, obs):
        return np.zeros(7, dtype=np.float32) if self.idle else super().act(obs)


# -- the protocol ------------------------------------------------------------------------------
def test_the_scripted_expert_solves_table_3():
    result = run_single_task("scripted", episodes=3, ep_len=144)
    assert result.results["tasks"] == list(TABLE_3_TASKS)
    assert result.results["complete"] and result.results["num_episodes_scored"] == 12
    assert all(rate >= 2 / 3 for rate in result.success_rates.values()), result.success_rates
    assert result.average_success_rate >= 0.9
    for chain in result.chains:
        assert chain["status"] == "ok" and len(chain["subtasks"]) == 1 and chain["subtasks"][0]["steps"] <= 144


def test_starts_do_not_depend_on_the_agent():
    random_agent, scripted_agent = RecordingRandomAgent(), RecordingScriptedAgent()
    random_run = run_single_task(random_agent, episodes=2)
    scripted_run = run_single_task(scripted_agent, episodes=2)
    assert len(random_agent.starts) == len(scripted_agent.starts) == 8
    for a, b in zip(random_agent.starts, scripted_agent.starts):
        np.testing.assert_array_equal(a, b)  # the physical start, bit for bit
    for a, b in zip(random_run.chains, scripted_run.chains):
        assert (a["tasks"], a["episode"], a["start_state"], a["env_seed"], a["agent_seed"]) == (
            b["tasks"], b["episode"], b["start_state"], b["env_seed"], b["agent_seed"])
        assert a["subtasks"][0]["instruction"] == b["subtasks"][0]["instruction"]


def test_an_episode_is_the_same_whatever_else_the_run_holds():
    """Episode k of a task depends on (seed, task, k): not on the other tasks or their order."""
    both = by_task_and_episode(run_single_task("random", tasks=("open_drawer", "turn_on_led")).chains)
    alone = by_task_and_episode(run_single_task("random", tasks=("turn_on_led",)).chains)
    assert alone == {key: {**chain, "chain": alone[key]["chain"]} for key, chain in both.items()
                     if key[0] == "turn_on_led"}
    other_seed = by_task_and_episode(run_single_task("random", tasks=("turn_on_led",), seed=1).chains)
    assert [c["env_seed"] for c in other_seed.values()] != [c["env_seed"] for c in alone.values()]


def test_an_options_object_gives_the_keywords_run():
    from susie_bench.evaluation import EvalOptions

    tasks = ("turn_on_led",)
    keywords = run_single_task("random", tasks=tasks, seed=3)
    options = run_single_task("random", tasks=tasks, options=EvalOptions(seed=3, progress=False))
    assert options.chains == keywords.chains and options.results["seed"] == 3


def test_every_start_lets_its_task_run():
    for task in single_task_names(calvin):
        starts = feasible_starts(calvin, task)
        for episode in range(5):
            start = choose_start(starts, 0, task, episode)
            assert calvin.is_valid_chain(start, (task,)) and calvin.applicable(task, start)
    assert len(single_task_names(calvin)) == 27  # the 7 that need another task first are out
    jobs = SingleTaskProtocol(("open_drawer", "turn_on_led"), 3).jobs(calvin, calvin.instructions("eval"), 0, 0, "D")
    assert [(job.tasks[0], job.episode) for job in jobs[:3]] == [
        ("open_drawer", 0), ("turn_on_led", 0), ("open_drawer", 1)]  # episode-major: partial runs stay even


# -- results.json -----------------------------------------------------------------------------
def test_results_json_per_task_numbers(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["run", "--protocol", "single-task", "--tasks", "open_drawer,turn_on_led,move_slider_left",
            "--episodes", "2", "--ep-len", "60", "--agent", f"{__name__}:IdleOnTasksAgent",
            "--agent-kwarg", 'idle_on=["turn_on_led"]', "--env", ENV, "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "| Drawer | LED | Slider |" not in printed and "| Slider | Drawer | LED |" in printed
    results = json.loads((out / RESULTS_FILE).read_text())
    assert results["protocol"] == "single-task" and results["complete"] is True
    assert results["tasks"] == ["open_drawer", "turn_on_led", "move_slider_left"]
    assert results["episodes_per_task"] == 2 and results["num_episodes"] == 6 and results["ep_len"] == 60
    assert results["success_rates"] == {"open_drawer": 1.0, "turn_on_led": 0.0, "move_slider_left": 1.0}
    assert results["task_info"] == {"open_drawer": {"success": 2, "total": 2},
                                    "turn_on_led": {"success": 0, "total": 2},
                                    "move_slider_left": {"success": 2, "total": 2}}
    assert results["average_success_rate"] == pytest.approx(2 / 3)
    assert results["command"] == shlex.join(["susie-bench", *argv])
    assert "per_episode" in results["seeds"]
    records = [json.loads(line) for line in (out / CHAINS_FILE).read_text().splitlines()]
    assert len(records) == 6 and all(len(r["tasks"]) == 1 for r in records)
    assert sorted((r["tasks"][0], r["episode"]) for r in records) == sorted(
        (t, e) for t in results["tasks"] for e in range(2))

    # A resume keeps the command that started the run and adds its own.
    assert main([*argv, "--resume"]) == 0
    resumed = json.loads((out / RESULTS_FILE).read_text())
    assert resumed["command"] == results["command"]
    assert resumed["resume_commands"] == [shlex.join(["susie-bench", *argv, "--resume"])]


def test_resume_gives_the_uninterrupted_results(tmp_path, monkeypatch):
    reference = run_single_task("random", episodes=3, out_dir=tmp_path / "reference")

    started, real_seed = [], RandomAgent.seed

    def seed_then_interrupt(self, seed):
        if len(started) == 5:  # Ctrl-C as the 6th episode starts
            raise KeyboardInterrupt
        started.append(seed)
        real_seed(self, seed)

    out = tmp_path / "run"
    monkeypatch.setattr(RandomAgent, "seed", seed_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        run_single_task("random", episodes=3, out_dir=out)
    monkeypatch.undo()
    assert json.loads((out / RESULTS_FILE).read_text())["complete"] is False
    assert len((out / CHAINS_FILE).read_text().splitlines()) == 5
    with open(out / CHAINS_FILE, "a") as f:
        f.write('{"chain": 5, "episode": 1, "stat')  # killed while writing a line

    with pytest.raises(RunConfigError, match="tasks: stored"):  # the run's own tasks, in its order
        run_single_task("random", episodes=3, tasks=tuple(reversed(TABLE_3_TASKS)), out_dir=out, resume=True)
    resumed = run_single_task("random", episodes=3, out_dir=out, resume=True, workers=2)
    assert resumed.chains == reference.chains
    assert fakes.comparable(resumed.results) == fakes.comparable(reference.results)
    assert (out / CHAINS_FILE).read_text() == (tmp_path / "reference" / CHAINS_FILE).read_text()


def test_resume_keeps_to_the_protocol(tmp_path):
    out = tmp_path / "chained"
    fakes.fake_evaluate("random", num_chains=2, out_dir=out)
    with pytest.raises(RunConfigError, match="it is a chains run, not a single-task one"):
        run_single_task("random", out_dir=out, resume=True)
    # a chained run from before results.json named its protocol resumes as a chained run
    results = json.loads((out / RESULTS_FILE).read_text())
    del results["protocol"]
    (out / RESULTS_FILE).write_text(json.dumps(results))
    assert fakes.fake_evaluate("random", num_chains=2, out_dir=out, resume=True).results["protocol"] == "chains"


def test_lockstep_batch_agent_equals_sequential():
    agent = fakes.BatchRandomAgent()
    lockstep = run_single_task(agent, episodes=2)
    assert agent.largest_batch == 3
    assert lockstep.chains == run_single_task("random", episodes=2).chains


def test_videos_of_each_tasks_first_episodes(tmp_path):
    out = tmp_path / "run"
    run_single_task("random", episodes=2, ep_len=2, tasks=("open_drawer", "turn_on_led"), out_dir=out, video=1)
    assert sorted(p.name for p in (out / "videos").iterdir()) == ["open_drawer_0000.mp4", "turn_on_led_0000.mp4"]


# -- Table 3 ------------------------------------------------------------------------------------
PAPER_MARKDOWN = (
    "| Oracle GCBC | paper | CALVIN | – | 144 | 0.52 | 0.74 | 1.00 | 0.36 | 0.66 |",
    "| SuSIE | paper | CALVIN | – | 144 | 0.86 | 0.96 | 0.98 | 1.00 | 0.95 |",
)


def test_table_3_beside_the_paper(tmp_path, capsys):
    scripted, random = tmp_path / "scripted", tmp_path / "random"
    run_single_task("scripted", episodes=1, ep_len=144, out_dir=scripted)
    run_single_task("random", episodes=1, ep_len=2, out_dir=random)
    assert main(["table", str(scripted), str(random / RESULTS_FILE)]) == 0
    table = capsys.readouterr().out
    assert "| Method | Source | Eval | Episodes | Steps | Slider | Lightbulb | Drawer | LED | Avg. |" in table
    assert "| scripted | ours | calvin-D | 1 | 144 | 1.00 | 1.00 | 1.00 | 1.00 | 1.00 |" in table
    assert "| random | ours | calvin-D | 1 | 2 | 0.00 | 0.00 | 0.00 | 0.00 | 0.00 |" in table
    for row in PAPER_MARKDOWN:
        assert row in table
    assert r"Oracle GCBC & paper & CALVIN & -- & 144 & 0.52 & 0.74 & 1.00 & 0.36 & 0.66 \\" in table
    assert r"scripted & ours & calvin-D & 1 & 144 & 1.00 & 1.00 & 1.00 & 1.00 & 1.00 \\" in table
    assert "Tasks completed in a row" not in table  # no Table 1 without chained runs

    assert main(["table", "--no-paper", "--format", "markdown", str(scripted)]) == 0
    table = capsys.readouterr().out
    assert "Oracle GCBC" not in table and "tabular" not in table and "| scripted | ours |" in table


def test_mixed_inputs_render_both_tables(tmp_path, capsys):
    single, chained = tmp_path / "single", tmp_path / "chained"
    run_single_task("random", episodes=1, ep_len=2, tasks=("open_drawer",), out_dir=single)
    assert main(["run", "--agent", "random", "--env", ENV, "--num-chains", "1", "--ep-len", "2",
                 "--out", str(chained), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["table", "--format", "markdown", str(single), str(chained)]) == 0
    table_1, table_3 = capsys.readouterr().out.split("\n\n| Method | Source | Eval | Episodes")
    assert "| random | ours | calvin-D | 1 | 0.00 |" in table_1 and "| SuSIE | paper | ABC→D | 100 |" in table_1
    # a run of Drawer alone: the paper's other columns stay, its average is marked as its own
    assert "| random | ours | calvin-D | 1 | 2 | – | – | 0.00 | – | 0.00‡ |" in table_3
    assert all(row in table_3 for row in PAPER_MARKDOWN) and "Average over the row's own tasks" in table_3


# -- errors ---------------------------------------------------------------------------------------
def usage_error(capsys, argv: list[str]) -> str:
    try:
        code = main(argv)
    except SystemExit as e:  # argparse
        code = e.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "error: " in err and "Traceback" not in err
    return err


def test_bad_tasks_are_a_clear_usage_error(tmp_path, capsys):
    out = tmp_path / "run"
    base = ["run", "--protocol", "single-task", "--episodes", "1", "--agent", "random", "--env", ENV,
            "--out", str(out), "--no-progress"]
    err = usage_error(capsys, [*base, "--tasks", "open_drawer,open_the_drawer"])
    assert "unknown task 'open_the_drawer'" in err and "Valid tasks: " in err
    assert all(task in err for task in single_task_names(calvin))
    err = usage_error(capsys, [*base, "--tasks", "stack_block"])
    assert "'stack_block' cannot start a single-task episode" in err and "open_drawer" in err
    assert "listed more than once: open_drawer" in usage_error(capsys, [*base, "--tasks", "open_drawer,open_drawer"])
    assert "comma-separated task names" in usage_error(capsys, [*base, "--tasks", "open_drawer,"])
    assert not out.exists()  # nothing was started
    assert "needs --episodes" in usage_error(capsys, [a for a in base if a not in ("--episodes", "1")])
    chained = ["run", "--agent", "random", "--env", ENV, "--out", str(out), "--no-progress"]
    assert "--tasks goes with --protocol single-task" in usage_error(
        capsys, [*chained, "--num-chains", "1", "--tasks", "open_drawer"])
    assert "--num-chains is required" in usage_error(capsys, chained)
    with pytest.raises(RunConfigError, match="not the string"):
        run_single_task("random", tasks="open_drawer")
