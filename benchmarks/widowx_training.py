"""Training samples/s and evaluation trials/hour of every method of the paper's real-world
tables (2-4), on a small bridge-like collection, through the product's own commands.

    python benchmarks/widowx_training.py                         # 40 demonstrations, 128 px, cpu configs
    python benchmarks/widowx_training.py --count 200 --steps 100 --trials 3

Every method trains with ``susie-bench train`` on the same data (``--config cpu``, ``--steps``
steps: its rate is the median ``samples_per_s`` of the run's metrics.csv past the first log
row, which holds start-up) and every agent then runs ``susie-bench run --env widowx-A`` on the
first ``--trials`` trials of one task (its rate: trials over the run's ``elapsed_s``). The
models are barely trained, so they fail every trial and use its whole 120 steps: trials/hour
is the lower bound of a run. One process at a time, on this machine's cores as torch takes
them; ``--threads 1`` is what the harness gives each of two workers on 2 cores.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

SCENE, TASK = "widowx-A", "eggplant_in_pot"
# method -> (train kind, extra train flags); the subgoal model twice, as Table 4
TRAININGS = {
    "lcbc": ("lcbc", ()),
    "moo": ("moo", ()),
    "gcbc (SuSIE's policy)": ("gcbc", ()),
    "oracle-gcbc": ("oracle-gcbc", ()),
    "subgoal, robot data": ("subgoal", ()),
    "subgoal, robot data + clips": ("subgoal", ("--clips", "{clips}")),
    "video (UniPi)": ("video", ()),
    "inverse dynamics (UniPi)": ("inverse-dynamics", ()),
}
# agent -> its model directories' --agent-kwarg names -> the trainings above
AGENTS = {
    "lcbc": {"checkpoint": "lcbc"},
    "moo": {"checkpoint": "moo"},
    "oracle-gcbc": {"checkpoint": "oracle-gcbc"},
    "susie": {"subgoal": "subgoal, robot data", "policy": "gcbc (SuSIE's policy)"},
    "unipi": {"video": "video (UniPi)", "inverse_dynamics": "inverse dynamics (UniPi)"},
}


def command(*args: str) -> None:
    print("$", " ".join(args), flush=True)
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL)


def samples_per_s(run: Path) -> float:
    with open(run / "metrics.csv", newline="") as f:
        rates = [float(row["samples_per_s"]) for row in csv.DictReader(f) if row["samples_per_s"]]
    return statistics.median(rates[1:] or rates)


def final_model(run: Path) -> Path:
    return run / "checkpoints" / (run / "checkpoints" / "LATEST").read_text().strip() / "model"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=40, help="demonstrations (and clips) to collect")
    parser.add_argument("--image-size", type=int, default=128)
    parser.add_argument("--steps", type=int, default=40, help="training steps per method")
    parser.add_argument("--trials", type=int, default=2, help="trials of one scene-A task per agent")
    parser.add_argument("--threads", type=int, default=None, help="--agent-kwarg threads=N for the agents")
    parser.add_argument("--work", default=None, help="directory for data and runs (default: a temporary one)")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work or tmp)
        data, clips = work / "bridge", work / "clips"
        exe = str(Path(sys.executable).with_name("susie-bench"))
        for root, env in ((data, "bridge-like"), (clips, "video")):
            if not (root / "training" / "collection.json").exists():
                command(exe, "collect", "--env", env, "--trajectories", str(args.count), "--image-size",
                        str(args.image_size), "--compress", "--out", str(root), "--no-progress")
        rates, models = {}, {}
        for method, (kind, flags) in TRAININGS.items():
            out = work / "runs" / method.split(",")[0].split(" ")[0] / ("clips" if "--clips" in flags else "robot")
            flags = tuple(flag.format(clips=clips) for flag in flags)
            command(exe, "train", kind, "--data", str(data), "--config", "cpu", "--steps", str(args.steps),
                    "--out", str(out), "--no-progress", *flags, *(("--resume",) if out.exists() else ()))
            rates[method], models[method] = samples_per_s(out), final_model(out)
        trials = {}
        for agent, kwargs in AGENTS.items():
            out = work / "eval" / agent
            agent_kwargs = [f"{name}={models[method]}" for name, method in kwargs.items()]
            if args.threads:
                agent_kwargs.append(f"threads={args.threads}")
            command(exe, "run", "--agent", agent, "--env", SCENE, "--tasks", TASK, "--episodes", str(args.trials),
                    "--out", str(out), "--no-progress", *(f"--agent-kwarg={k}" for k in agent_kwargs),
                    *(("--resume",) if out.exists() else ()))
            results = json.loads((out / "results.json").read_text())
            trials[agent] = 3600 * args.trials / results["elapsed_s"]

    print(f"\n{args.count} demonstrations at {args.image_size} px, cpu configs, {args.steps} steps each\n")
    print("| method | training samples/s |\n|---|---:|")
    for method, rate in rates.items():
        print(f"| {method} | {rate:.0f} |")
    print(f"\n| agent | trials/hour ({SCENE}, {TASK}, 120 steps each) |\n|---|---:|")
    for agent, rate in trials.items():
        print(f"| {agent} | {rate:.0f} |")


if __name__ == "__main__":
    main()
