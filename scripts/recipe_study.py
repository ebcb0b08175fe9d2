"""The LCBC recipe study: policy variants trained for the same wall time on the same data,
each evaluated on the same CALVIN chains in D, and the table that compares them.

    python scripts/recipe_study.py --data data/calvin_abc_d --out runs/recipe-study --minutes 45

For each variant, in order: a short probe run measures its training samples/s on this machine
(so that every variant gets ``--minutes`` of training, not the same number of steps), then
``susie-bench train lcbc ... --steps N`` trains it (N from the probe, recorded: the run repeats
exactly with its command), keeping a checkpoint every ``--curve-every`` steps; then
``susie-bench run`` evaluates its last checkpoint on ``--chains`` chains in D with CALVIN's
held-out phrasings, once per acting mode of the variant (deterministic, sampled, without
temporal ensembling). ``--curve VARIANT`` also evaluates the kept checkpoints (sampled, where
the variant is evaluated that way): success against samples seen. Every step is a command that
writes atomically and resumes, and the study's own state (``OUT/study.json``) records what
is done, so rerunning the same command after a kill picks up where it stopped. The table
(``OUT/table.md``, printed at the end) gives each evaluation's steps, samples seen, training
minutes, per-instruction success, average length and its 95% interval; ``OUT/tasks.md`` the
successes per task of each final evaluation.

Run it on an otherwise idle machine: the probe and the training share its cores with anything
else that runs.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

from _commands import complete, final_model, plot_curves, run, task_table

from susie_bench.evaluation.metrics import intervals, summarize
from susie_bench.files import write_json_atomic, write_text_atomic
from susie_bench.training.options import PolicyOptions
from susie_bench.training.policy import TRAIN_PRESETS

LOG_EVERY = PolicyOptions.__dataclass_fields__["log_every"].default



@dataclass(frozen=True)
class Variant:
    """A training recipe (extra ``susie-bench train lcbc`` flags) and the acting modes it is
    evaluated in (``--agent-kwarg`` sets)."""

    train_flags: tuple[str, ...]
    modes: dict[str, tuple[str, ...]] = field(default_factory=lambda: {"deterministic": ()})


SAMPLED = {"deterministic": (), "sampled": ("deterministic=false",)}
GROUNDED = ("grounding=nearest-task",)  # held-out phrasings mapped onto the trained ones
# In the order run. The first round (40 minutes each, 2.1M frames) put the diffusion head far
# ahead of chunk regression at 96 px (average length 0.14 deterministic, 0.30 sampled, against
# 0.05), so image size and chunk length are then varied on the diffusion head; the regression
# variants at 64 px and with 8-step chunks stay defined, to run with --variants.
VARIANTS = {
    "diffusion-96": Variant((), {**SAMPLED, "sampled-grounded": ("deterministic=false", *GROUNDED),  # shipped cpu
                                 "sampled-no-ensemble": ("deterministic=false", "ensemble=false")}),
    "regression-96": Variant(("--action-head", "regression"),
                             {"deterministic": (), "no-ensemble": ("ensemble=false",), "grounded": GROUNDED}),
    "diffusion-64": Variant(("--image-size", "64"), SAMPLED),
    "diffusion-96-h8": Variant(("--horizon", "8"), SAMPLED),
    "regression-64": Variant(("--action-head", "regression", "--image-size", "64")),
    "regression-96-h8": Variant(("--action-head", "regression", "--horizon", "8")),
}
DEFAULT_VARIANTS = ("diffusion-96", "regression-96", "diffusion-64", "diffusion-96-h8")


def curve_mode(name: str) -> str:
    """The acting mode of a variant's learning curve: sampled where it has that mode (the study
    found it the better one), else its first."""
    modes = VARIANTS[name].modes
    return "sampled" if "sampled" in modes else next(iter(modes))


def training_minutes(metrics: Path) -> float:
    """A run's training wall time from its metrics.csv, over every process that trained it: each
    resumed process counts its ``elapsed_s`` from its own start, so the time is the sum of each
    stretch's last value (a stretch ends where ``elapsed_s`` drops)."""
    with open(metrics, newline="") as f:
        elapsed = [float(row["elapsed_s"]) for row in csv.DictReader(f)]
    ends = [a for a, b in zip(elapsed, elapsed[1:]) if b < a] + elapsed[-1:]
    return sum(ends) / 60


class Study:
    def __init__(self, args: argparse.Namespace):
        self.args, self.out = args, Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.state_path = self.out / "study.json"
        self.batch = TRAIN_PRESETS[args.config]["batch_size"]
        settings = {"data": str(Path(args.data).resolve()), "minutes": args.minutes, "chains": args.chains,
                    "ep_len": args.ep_len,
                    "config": args.config, "curve_every": args.curve_every, "probe_steps": args.probe_steps}
        if args.steps is not None:  # added later: studies made before it keep their settings
            settings["steps"] = args.steps
        self.state = json.loads(self.state_path.read_text()) if self.state_path.exists() else {
            "settings": settings, "variants": {}}
        if self.state["settings"] != settings:
            sys.exit(f"error: {self.state_path} was made with {self.state['settings']}; use those settings or a new --out")

    def save(self) -> None:
        write_json_atomic(self.state_path, self.state)

    def train_command(self, name: str, out: Path, steps: int, resume: bool, keep: bool) -> list[str]:
        command = ["susie-bench", "train", "lcbc", "--data", self.args.data, "--config", self.args.config,
                   "--out", str(out), "--steps", str(steps), "--paraphrases", "--no-pack-images", "--no-progress",
                   *VARIANTS[name].train_flags]
        if keep:
            command += ["--keep-every", str(self.args.curve_every)]
        return command + (["--resume"] if resume else [])

    def probe(self, name: str) -> dict:
        """Samples/s of ``name`` on this machine: a fresh run of ``--probe-steps`` steps, the rate
        of its metrics rows after the first (which carries the start-up)."""
        state = self.state["variants"].setdefault(name, {})
        if "samples_per_s" not in state:
            out = self.out / "probe" / name
            if out.exists():
                import shutil

                shutil.rmtree(out)
            run(self.train_command(name, out, self.args.probe_steps, False, False), self.out / "study.log")
            with open(out / "metrics.csv", newline="") as f:
                rates = [float(r["samples_per_s"]) for r in csv.DictReader(f)][1:]
            state["samples_per_s"] = sum(rates) / len(rates)
        if "steps" not in state:
            steps = self.args.steps or int(self.args.minutes * 60 * state["samples_per_s"] / self.batch)
            state["steps"] = max(LOG_EVERY, steps - steps % LOG_EVERY)  # a checkpoint falls on a metrics row
            self.save()
        return state

    def train(self, name: str) -> Path:
        state = self.probe(name)
        out = self.out / "runs" / name
        final = final_model(out, state["steps"])
        if not final.is_dir():
            run(self.train_command(name, out, state["steps"], (out / "run.json").exists(), True),
                self.out / "study.log")
            state["train_minutes"] = training_minutes(out / "metrics.csv")
            state["command"] = shlex.join(self.train_command(name, out, state["steps"], False, True))
            self.save()
        return final

    def evaluate(self, name: str, model: Path, mode: str, tag: str) -> Path:
        out = self.out / "eval" / f"{name}-{mode}{tag}"
        results = out / "results.json"
        if complete(results):
            return out
        kwargs = [f"checkpoint={model}", *VARIANTS[name].modes[mode]]
        command = ["susie-bench", "run", "--agent", "lcbc", "--env", "calvin-D", "--num-chains", str(self.args.chains),
                   "--ep-len", str(self.args.ep_len), "--workers", str(self.args.workers), "--out", str(out),
                   "--no-progress"]
        command += [a for kw in kwargs for a in ("--agent-kwarg", kw)]
        run(command + (["--resume"] if out.exists() else []), self.out / "study.log")
        return out

    def curve(self, name: str) -> None:
        """The variant's success at every ``--curve-every`` checkpoint in its curve mode (the
        last one's is its main evaluation; the latest periodic checkpoints are not points)."""
        final = self.state["variants"][name]["steps"]
        mode = curve_mode(name)
        for model in sorted((self.out / "runs" / name / "checkpoints").glob("[0-9]*/model")):
            step = int(model.parent.name)
            if step % self.args.curve_every == 0 and step != final:
                self.evaluate(name, model, mode, f"-step{step}")

    def curve_plot(self, names: list[str]) -> Path | None:
        """OUT/curve.png: average length (95% interval) against samples seen, one line per
        variant of ``names`` (its evaluations in its curve mode at the kept checkpoints)."""
        curves = {}
        for name in names:
            mode = curve_mode(name)
            points = curves.setdefault(f"{name} ({mode})", [])
            final = self.state["variants"].get(name, {}).get("steps")
            runs = [*(self.out / "eval").glob(f"{name}-{mode}-step*/results.json"),
                    self.out / "eval" / f"{name}-{mode}" / "results.json"]
            for results in runs:
                if not complete(results):
                    continue
                records = [json.loads(line) for line in open(results.parent / "chains.jsonl")]
                _, _, step = results.parent.name.rpartition("-step")
                step = int(step) if results.parent.name != f"{name}-{mode}" else final
                low, high = intervals(records)["avg_seq_len"]
                points.append((step * self.batch, summarize(records)["avg_seq_len"], low, high))
        path = self.out / "curve.png"
        return path if plot_curves(path, curves, f"average length, {self.args.chains} chains in D") else None

    def evaluations(self) -> list[tuple[str, str, str, Path]]:
        """(variant, acting mode, curve step or "", run directory) of every complete evaluation."""
        found = []
        for results in sorted((self.out / "eval").glob("*/results.json")):
            if not complete(results):
                continue
            name = next(n for n in sorted(VARIANTS, key=len, reverse=True) if results.parent.name.startswith(n + "-"))
            mode, _, step = results.parent.name[len(name) + 1:].partition("-step")
            found.append((name, mode, step, results.parent))
        return found

    def task_table(self) -> str:
        """Successes / attempts per task (rows) of each variant's final evaluations (columns)."""
        return task_table([(f"{name} {mode}", json.loads((run_dir / "results.json").read_text())["task_info"])
                           for name, mode, step, run_dir in self.evaluations() if not step])

    def table(self) -> str:
        lines = ["| variant | acting | steps | samples seen | training min | 1 | 2 | 3 | 4 | 5 | avg len (95% CI) |",
                 "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
        for name, mode, step, run_dir in self.evaluations():
            state = self.state["variants"].get(name, {})
            steps = int(step) if step else state.get("steps", 0)
            records = [json.loads(line) for line in (run_dir / "chains.jsonl").read_text().splitlines()]
            metrics, ci = summarize(records), intervals(records)
            rates = " | ".join(f"{metrics['chain_sr'][str(i)]:.2f}" for i in range(1, 6))
            low, high = ci["avg_seq_len"]
            minutes = state.get("train_minutes", 0.0) * steps / max(state.get("steps", steps), 1)
            lines.append(f"| {name} | {mode} | {steps} | {steps * self.batch:,} | {minutes:.0f} | {rates} | "
                         f"{metrics['avg_seq_len']:.2f} ({low:.2f}-{high:.2f}) |")
        return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="the collection (CALVIN's layout, training + validation)")
    parser.add_argument("--out", required=True, help="the study's directory (new, or one to continue)")
    parser.add_argument("--minutes", type=float, default=45.0, help="training wall time per variant (default 45)")
    parser.add_argument("--steps", type=int, default=None,
                        help="train every variant for these steps instead (equal steps, not equal time; the probe "
                             "still measures each one's samples/s)")
    parser.add_argument("--chains", type=int, default=100, help="evaluation chains in D (default 100)")
    parser.add_argument("--variants", default=",".join(DEFAULT_VARIANTS),
                        help=f"comma-separated, in order (default {','.join(DEFAULT_VARIANTS)}; defined: "
                             f"{','.join(VARIANTS)})")
    parser.add_argument("--curve", default="", help="comma-separated variants whose kept checkpoints are evaluated")
    parser.add_argument("--curve-every", type=int, default=1000, help="steps between kept checkpoints (default 1000)")
    parser.add_argument("--probe-steps", type=int, default=150, help="steps of the speed probe (default 150)")
    parser.add_argument("--ep-len", type=int, default=360, help="steps per instruction (default 360, CALVIN's)")
    parser.add_argument("--workers", type=int, default=2, help="evaluation workers (default 2)")
    parser.add_argument("--config", default="cpu", help="the named policy config (tiny: tests)")
    args = parser.parse_args()
    names = [n for n in args.variants.split(",") if n]
    unknown = [n for n in names + [c for c in args.curve.split(",") if c] if n not in VARIANTS]
    if unknown:
        sys.exit(f"error: unknown variants {unknown}; expected among {list(VARIANTS)}")
    study = Study(args)
    for name in names:
        model = study.train(name)
        for mode in VARIANTS[name].modes:
            study.evaluate(name, model, mode, "")
    for name in (c for c in args.curve.split(",") if c):
        study.curve(name)
    table = study.table()
    write_text_atomic(study.out / "table.md", table)
    write_text_atomic(study.out / "tasks.md", study.task_table())
    print(table)
    curve = [c for c in args.curve.split(",") if c]
    if curve and (path := study.curve_plot(curve)):
        print(f"learning curves: {path}")


if __name__ == "__main__":
    main()
