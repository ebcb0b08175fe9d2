"""scripts/calvin_agents.py end to end on a tiny dataset: each method's models trained in order,
its evaluations as soon as they exist, the learning curve, the tables, and a rerun that redoes
nothing."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from test_policy import write_dataset

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "calvin_agents.py"


def agents(data: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), "--data", str(data), "--out", str(out), "--config", "tiny",
               "--steps", "lcbc=100,gcbc=100,subgoal=50,oracle-gcbc=50", "--keep-every", "50", "--chains", "2",
               "--episodes", "1", "--ep-len", "6", "--workers", "1", "--methods", "lcbc,susie,oracle-gcbc",
               "--curve", "lcbc,gcbc,oracle-gcbc", *extra]
    return subprocess.run(command, capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_every_method_is_trained_evaluated_and_tabulated(tmp_path):
    data = write_dataset(tmp_path / "data", frames=40)
    out = tmp_path / "agents"
    done = agents(data, out)
    assert done.returncode == 0, done.stdout + done.stderr
    state = json.loads((out / "agents.json").read_text())
    assert list(state["models"]) == ["lcbc", "gcbc", "subgoal", "oracle-gcbc"]  # the order trained; no moo
    assert "--steps 100 --keep-every 50" in state["models"]["lcbc"]["command"]
    evaluated = sorted(p.name for p in (out / "eval").iterdir())
    assert evaluated == sorted(["lcbc-ABC-D-sampled", "lcbc-ABC-D-deterministic", "lcbc-ABC-D-sampled-grounded",
                                "lcbc-ABC-D-sampled-step50", "susie-ABC-D-sampled", "susie-ABC-D-deterministic",
                                "susie-ABC-D-sampled-grounded", "susie-ABC-D-table3-sampled",
                                "susie-ABC-D-table3-deterministic", "susie-ABC-D-sampled-step50",
                                "oracle-gcbc-ABC-D-table3-sampled", "oracle-gcbc-ABC-D-table3-deterministic"])
    for name in evaluated:
        results = json.loads((out / "eval" / name / "results.json").read_text())
        assert results["complete"]
    step50 = json.loads((out / "eval" / "susie-ABC-D-sampled-step50" / "results.json").read_text())
    assert "runs/gcbc/checkpoints/0000050/model" in step50["command"]  # the curve varies the policy only
    assert "runs/subgoal/checkpoints/0000050/model" in step50["command"]
    curve = (out / "curve.md").read_text().splitlines()
    assert [row.split(" | ")[2] for row in curve[2:]] == ["400", "800", "400", "800", "400"]  # tiny's batch of 8
    assert "avg len" in curve[2] and "success rate" in curve[-1]  # Oracle GCBC's is Table 3's
    assert (out / "curve.png").stat().st_size > 1000
    table = (out / "table.md").read_text()
    assert table in done.stdout and "paper" in table
    tasks = (out / "tasks.md").read_text().splitlines()
    assert tasks[0].count("|") == 1 + 10 + 1  # the ten final evaluations
    again = agents(data, out)  # everything done is kept
    assert again.returncode == 0 and "$ susie-bench" not in again.stdout
    changed = agents(data, out, "--chains", "3")
    assert changed.returncode != 0 and "was made with" in changed.stderr
