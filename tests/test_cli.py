"""``susie-bench run / table / tasks``, including a run killed with SIGKILL and resumed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # the fakes live in test_evaluation
import test_evaluation as fakes  # noqa: E402

from susie_bench.cli import main  # noqa: E402
from susie_bench.evaluation.rundir import CHAINS_FILE, RESULTS_FILE  # noqa: E402
from conftest import kill_when  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def run_args(out: Path, *extra: str, num_chains: int = 6, ep_len: int = 20) -> list[str]:
    return ["run", "--agent", "random", "--env", fakes.FAKE_ENV, "--task-suite", fakes.FAKE_SUITE,
            "--num-chains", str(num_chains), "--ep-len", str(ep_len), "--out", str(out), "--no-progress", *extra]


def load_results(out: Path) -> dict:
    return json.loads((out / RESULTS_FILE).read_text())


def test_run_then_table(tmp_path, capsys):
    out = tmp_path / "random"
    assert main(run_args(out, "--video", "1", "--agent-kwarg", "action_dim=7")) == 0
    printed = capsys.readouterr().out
    assert "| random | ours |" in printed and str(out) in printed
    results = load_results(out)
    assert results["complete"] and results["agent"]["kwargs"] == {"action_dim": 7}
    assert (out / "videos" / "chain_0000.mp4").exists()

    assert main(["table", str(out), str(out / RESULTS_FILE)]) == 0
    table = capsys.readouterr().out
    rates = " | ".join(f"{results['chain_sr'][str(i)]:.2f}" for i in range(1, 6))
    assert f"| random | ours | calvin-D | 6 | {rates} | {results['avg_seq_len']:.2f} |" in table
    assert "| SuSIE | paper | ABC→D | 100 | 0.87 | 0.69 | 0.49 | 0.38 | 0.26 | 2.69† |" in table
    assert "| UniPi (HiP) | paper | ABC→D | 25 |" in table
    assert r"\begin{tabular}" in table and r"SuSIE & paper & ABC$\rightarrow$D & 100 & 0.87" in table

    assert main(["table", "--no-paper", "--format", "markdown", str(out)]) == 0
    table = capsys.readouterr().out
    assert "SuSIE" not in table and "tabular" not in table


def test_table_marks_partial_runs(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(run_args(out)) == 0
    results = load_results(out)
    results["complete"], results["num_chains"] = False, 10
    (out / RESULTS_FILE).write_text(json.dumps(results))
    assert main(["table", "--no-paper", str(out)]) == 0
    assert "random (partial: 6/10 chains)" in capsys.readouterr().out


def test_usage_errors_exit_2(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(run_args(out)) == 0
    capsys.readouterr()
    assert main(run_args(out)) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(run_args(tmp_path / "new", "--agent-kwarg", "temperature=2")) == 2
    assert "does not take these arguments" in capsys.readouterr().err
    assert main(["table", str(tmp_path / "missing")]) == 2
    with pytest.raises(SystemExit) as excinfo:
        main(run_args(tmp_path / "new", "--agent-kwarg", "no-equals-sign"))
    assert excinfo.value.code == 2


def test_agent_error_exits_1_naming_chain_and_instruction(tmp_path, capsys):
    out = tmp_path / "run"
    args = run_args(out)
    args[args.index("random")] = f"{fakes.__name__}:FailingAgent"
    args += ["--agent-kwarg", "fail_on=close_drawer", "--agent-kwarg", f"succeed_on={json.dumps(fakes.FAKE_TASK_NAMES)}"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert "instruction" in err and "'please close_drawer'" in err and "boom in act" in err and "--resume" in err
    assert load_results(out)["complete"] is False


def test_tasks_lists_tasks_and_instructions(capsys):
    assert main(["tasks", "--task-suite", fakes.FAKE_SUITE]) == 0
    listing = capsys.readouterr().out
    assert "open_drawer" in listing and "please open_drawer" in listing
    assert main(["tasks", "--task-suite", fakes.FAKE_SUITE, "--instructions", "train"]) == 0
    listing = capsys.readouterr().out
    assert "kindly stack_block" in listing and "go stack_block" in listing


def test_tasks_lists_calvin(capsys):
    suite = fakes.require_calvin_suite()
    assert main(["tasks"]) == 0
    listing = capsys.readouterr().out
    assert len(suite.TASKS) == 34
    for task in suite.TASKS:
        assert task.name in listing and task.instruction_eval in listing


def test_resume_after_sigkill_gives_the_uninterrupted_numbers(tmp_path):
    num_chains = 10
    reference = tmp_path / "reference"
    assert main(run_args(reference, num_chains=num_chains)) == 0

    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(Path(fakes.__file__).parent)]),
           "FAKE_CALVIN_STEP_DELAY": "0.004"}
    process = subprocess.Popen([sys.executable, "-m", "susie_bench.cli", *run_args(out, num_chains=num_chains)],
                               env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    chains = out / CHAINS_FILE
    kill_when(process, lambda: chains.exists() and len(chains.read_text().splitlines()) >= 3, "run")
    finished = len((out / CHAINS_FILE).read_text().splitlines())
    assert 3 <= finished < num_chains
    assert load_results(out)["complete"] is False

    assert main(run_args(out, "--resume", "--workers", "2", num_chains=num_chains)) == 0
    resumed, expected = load_results(out), load_results(reference)
    assert resumed["complete"] is True
    for key in ("avg_seq_len", "chain_sr", "task_info", "num_chains_scored"):
        assert resumed[key] == expected[key]
    assert (out / CHAINS_FILE).read_text() == (reference / CHAINS_FILE).read_text()
