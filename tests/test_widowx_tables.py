"""scripts/widowx_tables.py end to end at toy sizes: every method of Tables 2-4 trained on one
bridge-like collection and its clips, every agent run in A, B and C, the tables."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from susie_bench.collection.bridge import BridgeConfig, collect

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "widowx_tables.py"


def tables(data: Path, clips: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    command = [sys.executable, str(SCRIPT), "--data", str(data), "--clips", str(clips), "--out", str(out),
               "--config", "tiny", "--policy-steps", "2", "--subgoal-steps", "2", "--video-steps", "2",
               "--inverse-steps", "2", "--ep-len", "2", "--workers", "1", "--agent-kwargs", "threads=1", *extra]
    return subprocess.run(command, capture_output=True, text=True, timeout=1500)


@pytest.mark.slow
def test_every_method_trains_and_runs_in_every_scene(tmp_path):
    data, clips = tmp_path / "bridge", tmp_path / "clips"
    collect(data, BridgeConfig(kind="robot", count=2, seed=3, image_size=48, max_steps=60), progress=False)
    collect(clips, BridgeConfig(kind="video", count=2, seed=1, image_size=32, max_steps=30), progress=False)
    out = tmp_path / "tables"
    done = tables(data, clips, out, "--more-episodes", "1")
    assert done.returncode == 0, done.stdout + done.stderr
    state = json.loads((out / "tables.json").read_text())
    assert sorted(state["models"]) == sorted(["lcbc", "moo", "oracle-gcbc", "gcbc", "subgoal-robot", "subgoal-clips",
                                              "video", "inverse-dynamics"])
    assert "--clips" in state["models"]["subgoal-clips"]["command"]
    # SuSIE runs as soon as its models exist, before LCBC trains; every scene's fixed trials first
    log = (out / "tables.log").read_text()
    assert log.index("--agent susie ") < log.index("train lcbc") < log.index("--agent lcbc ")
    assert log.index("--out " + str(out / "eval" / "susie-widowx-C")) < log.index("susie-widowx-A-1")
    runs = sorted(p.name for p in (out / "eval").iterdir())
    methods = ["lcbc", "moo", "oracle-gcbc", "susie", "susie-robot-only", "unipi"]
    assert runs == sorted(f"{m}-widowx-{s}{n}" for m in methods for s in "ABC" for n in ("", "-1"))
    for suffix, trials in (("", 10), ("-1", 1)):  # the protocol's 10 fixed trials; --more-episodes 1
        info = json.loads((out / "eval" / f"moo-widowx-B{suffix}" / "results.json").read_text())
        assert info["complete"] and {t["total"] for t in info["task_info"].values()} == {trials}
    # The runs use the models as exported (fp16, as they ship), acting as the CALVIN study chose.
    assert sorted(p.name for p in (out / "models").iterdir()) == sorted(f"{m}-widowx-tiny" for m in state["models"])
    commands = {m: json.loads((out / "eval" / f"{m}-widowx-A" / "results.json").read_text())["command"]
                for m in methods}
    assert f"checkpoint={out / 'models' / 'lcbc-widowx-tiny'}" in commands["lcbc"]
    assert "deterministic=false" in commands["lcbc"] and "deterministic=false" in commands["oracle-gcbc"]
    assert "deterministic=true" in commands["susie"] and "deterministic" not in commands["unipi"]
    shown = (out / "tables.md").read_text()
    assert shown in done.stdout and "Table 2" in shown and "Table 4" in shown
    assert (out / "tables.tex").read_text().count("\\begin{tabular}") >= 3 and (out / "tables-1.md").exists()
    again = tables(data, clips, out, "--more-episodes", "1")
    assert again.returncode == 0 and "$ susie-bench" not in again.stdout
