"""scripts/recipe_study.py end to end on a tiny dataset: probe, train for the budget, evaluate
in each acting mode, the learning curve, the table, and a rerun that redoes nothing."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from test_policy import write_dataset

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "recipe_study.py"


def study(data: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), "--data", str(data), "--out", str(out), "--config", "tiny",
               "--steps", "300", "--chains", "2", "--ep-len", "8", "--workers", "1", "--probe-steps", "100",
               "--curve-every", "100", *extra]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_the_study_trains_evaluates_and_tabulates_each_variant(tmp_path):
    data = write_dataset(tmp_path / "data")
    out = tmp_path / "study"
    done = study(data, out, "--variants", "regression-96,diffusion-96", "--curve", "regression-96,diffusion-96")
    assert done.returncode == 0, done.stdout + done.stderr
    state = json.loads((out / "study.json").read_text())
    for name in ("regression-96", "diffusion-96"):
        variant = state["variants"][name]
        assert variant["samples_per_s"] > 0 and variant["steps"] % 50 == 0  # any metrics row, not only a kept one
        assert f"--steps {variant['steps']}" in variant["command"]
    evaluated = sorted(p.name for p in (out / "eval").iterdir())
    steps = state["variants"]["regression-96"]["steps"]
    kept = sorted(int(p.name) for p in (out / "runs" / "regression-96" / "checkpoints").glob("[0-9]*"))
    assert steps == 300 and kept == [100, 200, 300]
    # the curves: sampled where the variant is evaluated sampled, else its first mode
    curve = {f"{name}-{mode}-step{k}" for name, mode in (("regression-96", "deterministic"), ("diffusion-96", "sampled"))
             for k in kept if k != steps}
    assert {"regression-96-deterministic", "regression-96-no-ensemble", "regression-96-grounded",
            "diffusion-96-deterministic", "diffusion-96-sampled", "diffusion-96-sampled-grounded",
            "diffusion-96-sampled-no-ensemble"} | curve == set(evaluated)
    for path in evaluated:
        assert json.loads((out / "eval" / path / "results.json").read_text())["complete"]
    table = (out / "table.md").read_text()
    assert table in done.stdout
    assert table.count("\n| regression-96 | deterministic |") >= 2 and "| diffusion-96 | sampled |" in table
    assert (out / "curve.png").stat().st_size > 1000 and "learning curves:" in done.stdout
    tasks = (out / "tasks.md").read_text().splitlines()
    assert tasks[0].count("|") == 1 + 7 + 1 and "regression-96 no-ensemble" in tasks[0]  # the seven final evaluations
    assert all(row.count("/") >= 1 for row in tasks[2:]) and len(tasks) > 2
    # Everything done is kept: a rerun trains and evaluates nothing again, and a periodic
    # checkpoint between two curve points (the last few are kept too) is not a point.
    checkpoints = out / "runs" / "diffusion-96" / "checkpoints"
    shutil.copytree(checkpoints / "0000100", checkpoints / "0000150")
    again = study(data, out, "--variants", "regression-96,diffusion-96", "--curve", "regression-96,diffusion-96")
    assert again.returncode == 0 and "$ susie-bench" not in again.stdout
    changed = study(data, out, "--chains", "3")  # another setting: refused
    assert changed.returncode != 0 and "was made with" in changed.stderr


def test_training_minutes_add_up_every_process_that_trained_the_run(tmp_path):
    sys.path.insert(0, str(SCRIPT.parent))
    try:
        from recipe_study import training_minutes
    finally:
        sys.path.remove(str(SCRIPT.parent))
    metrics = tmp_path / "metrics.csv"
    rows = [(50, 30.0), (100, 60.0), (150, 90.0), (200, 20.0), (250, 50.0)]  # resumed after step 150
    metrics.write_text("step,loss,lr,samples_per_s,val_loss,elapsed_s\n" +
                       "".join(f"{step},1,0.1,10,,{elapsed}\n" for step, elapsed in rows))
    assert training_minutes(metrics) == pytest.approx((90 + 50) / 60)
