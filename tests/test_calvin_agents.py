"""scripts/calvin_agents.py end to end on a tiny dataset: each method's models trained in order,
its evaluations as soon as they exist, the learning curve, the tables, and a rerun that redoes
nothing."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from test_policy import write_dataset

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "calvin_agents.py"


def agents(data: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), "--data", str(data), "--out", str(out), "--config", "tiny",
               "--steps", "lcbc=150,gcbc=100,subgoal=50,oracle-gcbc=50", "--keep-every", "50", "--chains", "2",
               "--episodes", "1", "--ep-len", "6", "--workers", "1", "--methods", "lcbc,susie,oracle-gcbc",
               "--curve", "lcbc,gcbc,oracle-gcbc", "--eval-dir", str(out.parent / "board"), *extra]
    return subprocess.run(command, capture_output=True, text=True, timeout=900)


def test_the_trend_meets_a_target_only_where_it_rises(monkeypatch):
    monkeypatch.syspath_prepend(str(SCRIPT.parent))
    from _commands import samples_to_reach

    a, b, samples = samples_to_reach([(1e5, 0.2), (1e6, 0.4), (1e7, 0.6)], 1.0)
    assert b == pytest.approx(0.2 / math.log(10)) and samples == pytest.approx(1e9)
    assert samples_to_reach([(1e5, 0.4), (1e6, 0.3), (1e7, 0.2)], 1.0)[2] is None


@pytest.mark.slow
def test_every_method_is_trained_evaluated_and_tabulated(tmp_path):
    data = write_dataset(tmp_path / "data", frames=40)
    out = tmp_path / "agents"
    done = agents(data, out)
    assert done.returncode == 0, done.stdout + done.stderr
    state = json.loads((out / "agents.json").read_text())
    assert list(state["models"]) == ["lcbc", "oracle-gcbc", "gcbc", "subgoal"]  # the order trained; no moo
    assert "--steps 150 --keep-every 50" in state["models"]["lcbc"]["command"]
    finals = sorted(p.name for p in (tmp_path / "board").iterdir())  # --eval-dir
    assert finals == sorted(f"{method}-tiny-ABC-D-{mode}" for method, mode in (
        ("lcbc", "sampled"), ("lcbc", "deterministic"), ("lcbc", "sampled-grounded"), ("susie", "sampled"),
        ("susie", "deterministic"), ("susie", "deterministic-grounded"), ("susie", "table3-sampled"),
        ("susie", "table3-deterministic"), ("oracle-gcbc", "table3-sampled"), ("oracle-gcbc", "table3-deterministic")))
    points = sorted(p.name for p in (out / "eval").iterdir())
    assert points == ["lcbc-tiny-ABC-D-sampled-step100", "lcbc-tiny-ABC-D-sampled-step50",
                      "susie-tiny-ABC-D-deterministic-step50"]
    # each curve right after its method's evaluations, SuSIE's paper row first
    log = (out / "agents.log").read_text()
    assert log.index("lcbc-tiny-ABC-D-sampled-step50") < log.index("train oracle-gcbc")
    assert log.index("susie-tiny-ABC-D-deterministic ") < log.index("susie-tiny-ABC-D-sampled ")
    for run_dir in [tmp_path / "board" / name for name in finals] + [out / "eval" / name for name in points]:
        assert json.loads((run_dir / "results.json").read_text())["complete"]
    # Every evaluation runs the models as exported (fp16, as they ship), not the runs' checkpoints.
    assert sorted(p.name for p in (out / "models").iterdir()) == ["gcbc-tiny", "lcbc-tiny", "oracle-gcbc-tiny",
                                                                  "subgoal-tiny"]
    lcbc = json.loads((tmp_path / "board" / "lcbc-tiny-ABC-D-sampled" / "results.json").read_text())
    assert f"checkpoint={out / 'models' / 'lcbc-tiny'}" in lcbc["command"]
    meta = json.loads((out / "models" / "lcbc-tiny" / "meta.json").read_text())
    assert meta["exported_dtype"] == "float16" and meta["exported_from"].endswith("runs/lcbc/checkpoints/0000150/model")
    step50 = json.loads((out / "eval" / "susie-tiny-ABC-D-deterministic-step50" / "results.json").read_text())
    assert f"policy={out / 'curve-models' / 'gcbc-tiny-step50'}" in step50["command"]  # the curve varies the policy
    assert f"subgoal={out / 'models' / 'subgoal-tiny'}" in step50["command"]
    curve = (out / "curve.md").read_text().split("\n\n")
    rows = curve[0].splitlines()
    assert [row.split(" | ")[2] for row in rows[2:]] == ["400", "800", "1,200", "400", "800", "400"]  # batch of 8
    assert "avg len" in rows[2] and "success rate" in rows[-1]  # Oracle GCBC's is Table 3's
    # three points or more: where the trend meets the paper's 1.31, if it rises
    (note,) = curve[1].strip().splitlines()
    assert note.startswith("lcbc: score = ") and ("1.31 at about" in note or "does not rise" in note)
    assert (out / "curve.png").stat().st_size > 1000
    table = (out / "table.md").read_text()
    assert table in done.stdout and "paper" in table
    tasks = (out / "tasks.md").read_text().splitlines()
    assert tasks[0].count("|") == 1 + 10 + 1  # the ten final evaluations
    again = agents(data, out)  # everything done is kept
    assert again.returncode == 0 and "$ susie-bench" not in again.stdout
    changed = agents(data, out, "--chains", "3")
    assert changed.returncode != 0 and "was made with" in changed.stderr
