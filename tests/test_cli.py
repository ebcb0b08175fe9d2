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
    assert "| random (action_dim=7) | ours |" in printed and str(out) in printed
    results = load_results(out)
    assert results["complete"] and results["agent"]["kwargs"] == {"action_dim": 7}
    assert (out / "videos" / "chain_0000.mp4").exists()

    assert main(["table", str(out), str(out / RESULTS_FILE)]) == 0
    table = capsys.readouterr().out
    rates = " | ".join(f"{results['chain_sr'][str(i)]:.2f}" for i in range(1, 6))
    assert f"| random (action_dim=7) | ours | calvin-D | 6 | {rates} | {results['avg_seq_len']:.2f} |" in table
    assert "| SuSIE | paper | ABC→D | 100 | 0.87 | 0.69 | 0.49 | 0.38 | 0.26 | 2.69† |" in table
    assert "| UniPi (HiP) | paper | ABC→D | 25 |" in table
    assert r"\begin{tabular}" in table and r"SuSIE & paper & ABC$\rightarrow$D & 100 & 0.87" in table

    assert main(["table", "--no-paper", "--format", "markdown", str(out)]) == 0
    table = capsys.readouterr().out
    assert "SuSIE" not in table and "tabular" not in table


def test_table_labels_rows_by_method_options_and_notes_runtime_ones(tmp_path, capsys):
    runs = []
    for name, kwargs in (("default", {"threads": 1}), ("sampled", {"deterministic": False, "threads": 1})):
        out = tmp_path / name
        assert main(run_args(out)) == 0
        results = load_results(out)
        results["agent"]["kwargs"] = kwargs
        (out / RESULTS_FILE).write_text(json.dumps(results))
        runs.append(str(out))
    capsys.readouterr()
    assert main(["table", "--no-paper", "--format", "markdown", *runs, runs[0]]) == 0
    table = capsys.readouterr().out
    assert "| random | ours |" in table and "| random (deterministic=False) | ours |" in table
    assert table.count("| random | ours |") == 2  # two rows with the same options: one note
    assert table.count("random: threads=1.") == 1 and table.count("random (deterministic=False): threads=1.") == 1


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


# -- clean errors: "susie-bench: error: ...", exit 2, no traceback ---------------------------------
def usage_error(capsys, argv: list[str]) -> str:
    """main(argv) fails as a usage error (its own or argparse's); the message it printed."""
    try:
        code = main(argv)
    except SystemExit as e:  # argparse
        code = e.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "error: " in err and "Traceback" not in err
    return err


def test_resume_of_an_empty_or_corrupt_results_json(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(run_args(out)) == 0
    for content, says in (("", "is empty"), ("{not json", "is not valid JSON"),
                          ('{"a": 1}', "is not a results file")):
        (out / RESULTS_FILE).write_text(content)
        err = usage_error(capsys, run_args(out, "--resume"))
        assert f"cannot resume the run in {out}" in err and says in err


def test_resume_after_results_json_was_deleted_says_one_thing(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(run_args(out)) == 0
    capsys.readouterr()
    (out / RESULTS_FILE).unlink()
    err = usage_error(capsys, run_args(out, "--resume"))
    assert "results.json is missing" in err and "chains.jsonl" in err
    assert "starting a new one" not in err and "pass --resume" not in err
    err = usage_error(capsys, run_args(out))  # and without --resume: no advice to add it
    assert "holds no run" in err and "--resume" not in err
    # --resume on a directory that is not there yet simply starts the run
    assert main(run_args(tmp_path / "fresh", "--resume")) == 0


def test_unusable_out(tmp_path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for extra in ((), ("--resume",)):
        assert "is an existing file, not a directory" in usage_error(capsys, run_args(a_file, *extra))
        assert "cannot create output directory /proc/susie" in usage_error(
            capsys, run_args(Path("/proc/susie"), *extra))
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert "cannot write to output directory" in usage_error(capsys, run_args(locked))
        assert "cannot create output directory" in usage_error(capsys, run_args(locked / "run"))


def test_table_errors_name_the_path(tmp_path, capsys):
    missing = tmp_path / "missing"
    assert f"{missing} does not exist" in usage_error(capsys, ["table", str(missing)])
    other = tmp_path / "other.json"
    other.write_text('{"loss": 0.1}')
    assert f"{other} is not a results file of susie-bench run" in usage_error(capsys, ["table", str(other)])
    other.write_text("")
    assert f"{other} is empty" in usage_error(capsys, ["table", str(other)])
    assert "without a results.json" in usage_error(capsys, ["table", str(tmp_path)])


def test_bad_numbers_do_not_name_internals(tmp_path, capsys):
    out = tmp_path / "run"
    for flag, value, says in (("--num-chains", "abc", "expected an integer >= 1, got 'abc'"),
                              ("--workers", "0", "expected an integer >= 1, got 0"),
                              ("--seed", "-1", "expected an integer >= 0, got -1"),
                              ("--video", "1.5", "expected an integer >= 0, got '1.5'")):
        err = usage_error(capsys, [*run_args(out), flag, value])
        assert f"argument {flag}: {says}" in err and "_int" not in err
    err = usage_error(capsys, ["collect", "--env", "calvin-A", "--frames", "many", "--out", str(out)])
    assert "argument --frames: expected an integer >= 1, got 'many'" in err


def test_agent_kwarg_forms(tmp_path, capsys):
    for bad, says in (("name", "expected NAME=VALUE"), ("=x", "expected NAME=VALUE"),
                      ("name=", "name= has no value")):
        assert says in usage_error(capsys, run_args(tmp_path / "run", "--agent-kwarg", bad))
    from susie_bench.cli import agent_kwarg
    assert agent_kwarg("steps=20") == ("steps", 20)
    assert agent_kwarg("ckpt=null") == ("ckpt", None)
    assert agent_kwarg("sizes=[1, 2]") == ("sizes", [1, 2])
    assert agent_kwarg('tag="007"') == ("tag", "007")
    assert agent_kwarg("ckpt=runs/a=b.pt") == ("ckpt", "runs/a=b.pt")  # not JSON: the text


def test_agent_module_in_the_current_directory(tmp_path, monkeypatch, capsys):
    (tmp_path / "my_cwd_agent.py").write_text(
        "from susie_bench.agents.random_agent import RandomAgent\n\n\nclass MyAgent(RandomAgent):\n    pass\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", ".", str(tmp_path))])
    args = run_args(tmp_path / "run", num_chains=2)
    args[args.index("random")] = "my_cwd_agent:MyAgent"
    assert main(args) == 0
    assert load_results(tmp_path / "run")["agent"]["name"] == "my_cwd_agent:MyAgent"
    args[args.index("my_cwd_agent:MyAgent")] = "no_such_cwd_agent:MyAgent"
    assert "cannot import 'no_such_cwd_agent:MyAgent': no module named" in usage_error(capsys, args)


def test_collect_checks_the_encoder_first(tmp_path, monkeypatch, capsys):
    from susie_bench import text_encoder

    monkeypatch.setattr(text_encoder, "ENCODER_MODULE", "no_such_encoder_package")
    monkeypatch.setenv(text_encoder.CACHE_ENV_VAR, str(tmp_path / "empty_cache"))
    out = tmp_path / "data"
    err = usage_error(capsys, ["collect", "--env", "calvin-A", "--frames", "10", "--out", str(out), "--no-progress"])
    assert "MiniLM encoder" in err and "pip install" in err
    assert not out.exists()  # nothing recorded


def test_video_on_resume_of_finished_chains_is_a_note(tmp_path, capsys, caplog):
    out = tmp_path / "run"
    assert main(run_args(out, "--video", "1")) == 0
    capsys.readouterr()
    assert main(run_args(out, "--video", "2", "--resume")) == 0  # a warning on stderr, not an error
    err = caplog.text
    assert "note: video=2: chains 0-1" in err and "not run again" in err and "1 of them will have no video" in err
    assert "error" not in err


def test_table_warns_about_different_simulator_versions(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(run_args(a)) == 0 and main(run_args(b)) == 0
    capsys.readouterr()
    assert main(["table", "--no-paper", str(a), str(b)]) == 0
    assert "MuJoCo" not in capsys.readouterr().err  # same versions: nothing to say
    results = load_results(b)
    results["versions"]["mujoco"] = "0.0.1"
    (b / RESULTS_FILE).write_text(json.dumps(results))
    assert main(["table", "--no-paper", str(a), str(b)]) == 0
    printed = capsys.readouterr()
    assert "susie-bench: warning: these results were made with different MuJoCo versions" in printed.err
    assert f"{b / RESULTS_FILE}: 0.0.1" in printed.err
    assert "Warning: these results were made with different MuJoCo versions" in printed.out  # footnote
    assert "% Warning: these results" in printed.out  # and in the LaTeX


# -- train: the flags are the trainers' options ----------------------------------------------------
@pytest.mark.parametrize("kind", ["lcbc", "gcbc", "oracle-gcbc", "moo", "subgoal", "video", "inverse-dynamics"])
def test_train_flags_default_to_the_trainers_options(kind):
    import dataclasses

    from susie_bench.cli import build_parser
    from susie_bench.training import TRAIN_COMMANDS, options_from_namespace

    parsed = options_from_namespace(build_parser().parse_args(["train", kind, "--data", "d", "--out", "o"]))
    options = TRAIN_COMMANDS[kind][1]
    kind_field = {"kind": kind} if any(f.name == "kind" for f in dataclasses.fields(options)) else {}
    assert parsed == options(data="d", out="o", command=parsed.command, **kind_field)
    assert parsed.checkpoint_minutes == (5.0 if kind in ("lcbc", "gcbc", "oracle-gcbc", "moo") else 10.0)


def test_train_switches_and_numbers_reach_the_options():
    from susie_bench.cli import build_parser
    from susie_bench.training import options_from_namespace

    def parse(*argv: str):
        return options_from_namespace(build_parser().parse_args(["train", *argv, "--data", "d", "--out", "o"]))

    subgoal = parse("subgoal", "--no-samples", "--no-progress", "--k-min", "3", "--checkpoint-minutes", "0.5",
                    "--init", "ip2p", "--resume")
    assert (subgoal.samples, subgoal.progress, subgoal.k_min, subgoal.checkpoint_minutes, subgoal.init,
            subgoal.resume) == (False, False, 3, 0.5, "ip2p", True)
    lcbc = parse("lcbc", "--paraphrases", "--init-from", "m", "--lr-schedule", "cosine", "--batch-size", "3")
    assert (lcbc.kind, lcbc.paraphrases, lcbc.init_from, lcbc.lr_schedule, lcbc.batch_size) == (
        "lcbc", True, "m", "cosine", 3)
    assert not hasattr(lcbc, "samples") and parse("video", "--no-samples").samples is False
    with pytest.raises(SystemExit):
        parse("subgoal", "--config", "paper")  # the subgoal model's configs are cpu, ip2p and tiny


def test_the_train_command_line_is_built_without_torch():
    code = ("import sys; from susie_bench.cli import build_parser; "
            "build_parser().parse_args(['train', 'lcbc', '--data', 'd', '--out', 'o']); "
            "assert 'torch' not in sys.modules, 'torch was imported'")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO, timeout=120)

