"""The WidowX scenes through the evaluation harness and ``susie-bench table``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from susie_bench import cli
from susie_bench.evaluation import RunConfigError, evaluate, evaluate_single_task, resolve_env_id
from susie_bench.evaluation.chain_runner import WIDOWX_TASK_SUITE, default_task_suite
from susie_bench.real_world_tables import PAPER_TABLE_2, our_columns, real_world_tables
from susie_bench.tasks import widowx as W


class StillAgent:
    """Holds the arm where it is, gripper open (state observations)."""

    obs_mode = "state"

    def reset(self, instruction: str) -> None:
        self.instruction = instruction

    def act(self, obs):
        return np.array([0, 0, 0, 0, 0, 0, 1.0], dtype=np.float32)


def _records(out):
    return [json.loads(line) for line in (out / "chains.jsonl").read_text().splitlines()]


def test_env_aliases_and_suites():
    assert resolve_env_id("widowx-A") == "susie_bench/WidowXSinkA-v0"
    assert resolve_env_id("widowx-c") == "susie_bench/WidowXTabletopC-v0"
    assert resolve_env_id("A") == "susie_bench/CalvinA-v0"  # bare letters stay CALVIN's
    assert default_task_suite("susie_bench/WidowXTabletopB-v0") == WIDOWX_TASK_SUITE
    assert default_task_suite("susie_bench/CalvinD-v0") == "susie_bench.tasks.calvin"
    with pytest.raises(ValueError, match="widowx-A, widowx-B, widowx-C"):
        resolve_env_id("widowx-Z")


def test_run_random_agent_writes_results_json_and_resumes(tmp_path, capsys):
    out = tmp_path / "random-C"
    argv = ["run", "--agent", "random", "--env", "widowx-C", "--episodes", "2", "--ep-len", "5",
            "--out", str(out), "--no-progress"]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "| C | Bowl to top |" in printed and "random" in printed
    results = json.loads((out / "results.json").read_text())
    assert results["protocol"] == "single-task" and results["fixed_trials"] is True
    assert results["task_suite"] == WIDOWX_TASK_SUITE and results["env"] == "susie_bench/WidowXTabletopC-v0"
    assert results["tasks"] == list(W.scene_tasks("C")) and results["num_episodes"] == 8
    assert results["ep_len"] == 5 and results["complete"] and results["num_physics_errors"] == 0
    assert set(results["success_rates"]) == set(W.scene_tasks("C"))
    records = _records(out)
    for record in records:  # each episode started from the task's fixed trial
        assert record["start_state"] == W.trial_start(record["tasks"][0], record["episode"])
        assert record["subtasks"][0]["instruction"] == W.TASKS_BY_NAME[record["tasks"][0]].instruction_eval
    assert cli.main([*argv, "--resume"]) == 0  # nothing left to run: the same numbers
    again = json.loads((out / "results.json").read_text())
    assert again["success_rates"] == results["success_rates"] and again["resume_commands"]


def test_defaults_are_the_papers_protocol(tmp_path):
    result = evaluate_single_task(StillAgent(), "widowx-B", ep_len=2, out_dir=tmp_path / "still", progress=False)
    assert result.results["episodes_per_task"] == W.TRIALS_PER_TASK
    assert result.results["tasks"] == ["pepper_in_pot", "pepper_in_bowl"]
    assert result.success_rates == {"pepper_in_pot": 0.0, "pepper_in_bowl": 0.0}
    # the default budget is the trial's
    parser_default = cli.build_parser().parse_args(["run", "--agent", "random", "--env", "widowx-B", "--out", "x"])
    assert parser_default.ep_len is None and W.TRIAL_STEPS == 120


def test_every_agent_meets_the_same_trials(tmp_path):
    kwargs = dict(episodes=2, tasks=("eggplant_in_pot",), ep_len=3, progress=False)
    evaluate_single_task("random", "widowx-A", out_dir=tmp_path / "random", seed=0, **kwargs)
    evaluate_single_task(StillAgent(), "widowx-A", out_dir=tmp_path / "still", seed=7, **kwargs)
    starts = [[r["start_state"] for r in _records(tmp_path / name)] for name in ("random", "still")]
    assert starts[0] == starts[1] == [W.trial_start("eggplant_in_pot", k) for k in range(2)]


def test_wrong_protocol_or_task_is_refused(tmp_path, capsys):
    code = cli.main(["run", "--agent", "random", "--env", "widowx-A", "--protocol", "chains", "--num-chains", "1",
                     "--out", str(tmp_path / "a")])
    assert code == 2 and "no chained evaluation" in capsys.readouterr().err
    code = cli.main(["run", "--agent", "random", "--env", "widowx-A", "--tasks", "crayon_in_bowl",
                     "--out", str(tmp_path / "b")])
    assert code == 2 and "another scene" in capsys.readouterr().err
    with pytest.raises(RunConfigError, match="no chained evaluation"):
        evaluate("random", "widowx-A", num_chains=1, progress=False)


def _fake_results(path, agent, scene, rates, episodes=10, kwargs=None):
    tasks = list(W.scene_tasks(scene))
    path.mkdir(parents=True)
    info = {t: {"success": round(rates[i] * episodes), "total": episodes} for i, t in enumerate(tasks)}
    results = {
        "protocol": "single-task", "task_suite": WIDOWX_TASK_SUITE, "agent": {"name": agent, "kwargs": kwargs},
        "complete": True, "instructions": {"set": "eval"}, "tasks": tasks, "episodes_per_task": episodes,
        "num_episodes": episodes * len(tasks), "num_episodes_scored": episodes * len(tasks), "ep_len": 120,
        "success_rates": {t: info[t]["success"] / episodes for t in tasks}, "average_success_rate": 0.0,
        "task_info": info, "env": f"susie_bench/WidowX{scene}", "scene": scene, "versions": {"mujoco": "4.1.0"},
    }
    (path / "results.json").write_text(json.dumps(results))
    return path


def test_tables_put_our_columns_beside_the_papers(tmp_path):
    a = _fake_results(tmp_path / "a", "susie", "A", [1.0, 0.9, 0.7])
    c = _fake_results(tmp_path / "c", "susie", "C", [0.6, 1.0, 0.9, 1.0])
    (column,) = our_columns([a, c])
    assert column.average("A") == pytest.approx(0.8667, abs=1e-4) and column.average("B") is None
    table_2, latex_2, table_3, _, table_4, _ = real_world_tables([a, c])
    assert table_2.startswith("Table 2") and "| A | Average | 0.63 | 0.47 | 0.00 | 0.43 | 0.87 | 0.87 (0.70–0.95) |" in table_2
    assert "| B | Bell pepper in pot | 0.10 | 0.00 | 0.00 | 0.00 | 0.50 | – |" in table_2
    assert "| C | Average | 0.18 | 0.10 | 0.05 | 0.75 | 0.88 | 0.88 (0.74–0.95) |" in table_2
    assert "RT-2-X: the paper's numbers only" in table_2 and "95% Wilson interval" in table_2
    assert r"\toprule" in latex_2 and "Oracle GCBC (paper)" in table_3
    assert "| A | Eggplant on plate | 0.70 | 1.00 | 1.00 (0.72–1.00) |" in table_3
    assert "| A |" not in table_4 and "BridgeData only (paper)" in table_4
    assert "| C | Average | 0.80 | 0.88 | 0.88 (0.74–0.95) |" in table_4
    assert [c.method for c in PAPER_TABLE_2] == ["LCBC", "MOO", "UniPi", "RT-2-X", "SuSIE"]
    # two runs of one agent on one scene with the same trials: which one is meant?
    twice = _fake_results(tmp_path / "a2", "susie", "A", [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="both hold"):
        our_columns([a, twice])
    # agents with different arguments or trials per task get their own columns, short headings
    other = _fake_results(tmp_path / "a3", "lcbc", "A", [0.5, 0.5, 0.5], kwargs={"checkpoint": "x"})
    more = _fake_results(tmp_path / "a4", "lcbc", "A", [0.5, 0.5, 0.5], episodes=50, kwargs={"checkpoint": "x"})
    again = _fake_results(tmp_path / "a5", "lcbc", "A", [0.5, 0.5, 0.5], kwargs={"checkpoint": "y"})
    columns = our_columns([a, other, more, again])
    assert [col.method for col in columns] == ["susie", "lcbc (checkpoint=x)", "lcbc (checkpoint=x)",
                                               "lcbc (checkpoint=y)"]
    assert [col.header for col in columns] == ["susie", "lcbc #1", "lcbc, 50 trials", "lcbc #2"]
    # each table holds the agents that run its methods, and the references
    scripted = _fake_results(tmp_path / "s", "scripted", "A", [1.0, 1.0, 1.0])
    table_2, _, table_3, _, table_4, _ = real_world_tables([other, scripted])
    assert "| lcbc | scripted |" in table_2 and "| SuSIE (paper) | scripted |" in table_3
    assert "lcbc: lcbc (checkpoint=x), 10 trials per task" in table_2 and "lcbc" not in table_3 + table_4


def test_table_command_renders_widowx_runs(tmp_path, capsys):
    b = _fake_results(tmp_path / "b", "random", "B", [0.0, 0.1])
    assert cli.main(["table", str(b), "--format", "markdown"]) == 0
    printed = capsys.readouterr().out
    assert "Table 2" in printed and "Table 3 (real)" in printed and "Table 4" in printed
    assert "| B | Bell pepper in bowl | 0.30 | 0.10 | 0.10 | 0.00 | 0.50 | 0.10 (0.02–0.40) |" in printed
    assert cli.main(["table", str(b), "--no-paper", "--format", "markdown"]) == 0
    printed = capsys.readouterr().out
    assert "(paper)" not in printed and "Table 4" not in printed
