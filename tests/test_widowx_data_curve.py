"""scripts/widowx_data_curve.py end to end at toy sizes: collect, train, evaluate in A-C, the table."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "widowx_data_curve.py"


def curve(out: Path, *extra: str) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), "--out", str(out), "--sizes", "3,2", "--scenes", "2",
               "--val-trajectories", "1", "--config", "tiny", "--steps", "2", "--episodes", "1", "--ep-len", "2",
               "--image-size", "32", "--max-steps", "80", "--workers", "1", "--placements", "1", *extra]
    return subprocess.run(command, capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_the_curve_collects_trains_and_evaluates_each_size(tmp_path):
    out = tmp_path / "curve"
    done = curve(out)
    assert done.returncode == 0, done.stdout + done.stderr
    state = json.loads((out / "curve.json").read_text())
    assert sorted(state["points"]) == ["2", "3"]
    for size, point in state["points"].items():
        assert point["A"][1] == 3 and point["B"][1] == 2 and point["C"][1] == 4  # one trial per task
        assert sum(trials for _, trials in point["placements"].values()) == 1  # the control: --placements 1
        assert f"--data {out / 'data' / size}" in point["train"]
        manifest = json.loads((out / "data" / size / "training" / "collection.json").read_text())
        assert manifest["complete"] and len(manifest["trajectories"]) == int(size)
        results = json.loads((out / "eval" / f"{size}-B" / "results.json").read_text())
        assert "deterministic=false" in results["command"]  # the chosen recipe acts sampled
    table = (out / "table.md").read_text()
    assert table in done.stdout and table.index("| 2 |") < table.index("| 3 |")
    assert "held-out placements" in table and table.splitlines()[2].count("|") == 7
    again = curve(out)
    assert again.returncode == 0 and "$ susie-bench" not in again.stdout
    assert curve(out, "--steps", "3").returncode != 0


@pytest.mark.slow
def test_curve_every_evaluates_the_kept_checkpoints_too(tmp_path):
    out = tmp_path / "curve"
    assert curve(out, "--sizes", "2", "--steps", "100", "--curve-every", "30").returncode != 0  # 30 ∤ 100
    done = curve(out, "--sizes", "2", "--steps", "100", "--curve-every", "50")
    assert done.returncode == 0, done.stdout + done.stderr
    point = json.loads((out / "curve.json").read_text())["points"]["2"]
    assert "--keep-every 50" in point["train"] and sorted(point["at"]) == ["50"]
    assert point["at"]["50"]["A"][1] == 3 and sum(t for _, t in point["at"]["50"]["placements"].values()) == 1
    results = json.loads((out / "eval" / "2-step50-A" / "results.json").read_text())
    assert "checkpoints/0000050/model" in results["command"]
    rows = [line for line in (out / "table.md").read_text().splitlines() if line.startswith("| 2 |")]
    assert [row.split("|")[2].strip() for row in rows] == ["50", "100"]
