"""The paper's CALVIN agents retrained on one collection: every learned model of Tables 1 and 3
trained with the chosen `cpu` recipe, then each agent evaluated on chains in D (and Table 3's
single tasks), with learning curves.

    python scripts/calvin_agents.py --data data/calvin_abc_d_all --out runs/calvin-agents

Trains, in order, each with ``susie-bench train KIND --config cpu`` (``--no-pack-images``: the
images of a CALVIN-scale set do not fit a disk twice) and resuming after a kill: LCBC, Oracle
GCBC, SuSIE's goal-conditioned policy (``gcbc``), SuSIE's subgoal model and MOO, each for its
``--steps`` and keeping a checkpoint every ``--keep-every`` steps. Each trained model is exported
as it ships (``susie-bench export``, fp16) to ``--models-dir`` as ``<model>-<config>``, and the
evaluations run those copies. As soon as a method's models exist, ``susie-bench run`` evaluates
it into ``--eval-dir``: ``--chains`` chains in D with CALVIN's held-out phrasings
(``<method>-<config>-ABC-D-sampled``, ``-deterministic``, and with ``grounding=discriminant``
LCBC's ``-sampled-grounded`` and SuSIE's ``-deterministic-grounded``), and for SuSIE and Oracle
GCBC Table 3's protocol (``-table3-sampled``, ``-table3-deterministic``: 25 episodes per task).
Right after a method's evaluations, every kept checkpoint of its ``--curve`` policies is exported
and evaluated in the method's first evaluation (``OUT/eval/...-step<N>``): success against
samples seen, ``OUT/curve.md`` and ``OUT/curve.png``; from three points on, ``curve.md`` also
says where the points' log-linear trend reaches the paper's score, in samples and hours.
``OUT/table.md`` is ``susie-bench table`` of the final evaluations (the paper's rows beside ours,
95% intervals) and ``OUT/tasks.md`` their successes per task. Everything done is recorded
(``OUT/agents.json``), so rerunning the same command picks up where it stopped, across sessions.

Shipping is the same command from the repository's root with ``--models-dir
susie_bench/checkpoints --eval-dir leaderboard``: the models replace the shipped ones as they are
trained, and each evaluation is a leaderboard entry whose command names the shipped model by its
path in the repository, so it reruns from a clean clone.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import statistics
import subprocess
import sys
from pathlib import Path

from _commands import complete, export, final_model, plot_curves, run, samples_to_reach, task_table

from susie_bench.evaluation.metrics import intervals, summarize, wilson_interval
from susie_bench.files import write_json_atomic, write_text_atomic
from susie_bench.tables import PAPER_TABLE_1, PAPER_TABLE_3

# model -> (train kind, flags, default steps), in the order trained. The policies train at
# ~200 samples/s of 64 on 2 cores (the 64 px cpu recipe), so 10k steps take about 55 minutes;
# the subgoal model at ~1.1 s a step of 32, 10k steps in about 3 hours. LCBC gets the most: its
# curve, from the recipe study's 0.4M samples to 2.6M, is what says how far samples go.
# The cheap answers come first: Oracle GCBC's bar takes about 1.5 hours with its evaluations,
# SuSIE's two models and evaluations most of a day; MOO, not a method of the paper's CALVIN
# tables, comes last.
MODELS = {
    "lcbc": ("lcbc", ("--paraphrases", "--no-pack-images"), 40_000),
    "oracle-gcbc": ("oracle-gcbc", ("--no-pack-images",), 15_000),
    "gcbc": ("gcbc", ("--no-pack-images",), 30_000),
    "subgoal": ("subgoal", ("--no-pack-images",), 10_000),
    "moo": ("moo", ("--paraphrases", "--no-pack-images"), 15_000),
}
# method -> (agent, --agent-kwarg name -> model, evaluations): an evaluation is (suffix, agent
# kwargs), on the chains or, with a "-table3" suffix, on Table 3's single tasks, in the order run
# (the first is the one a curve repeats). Each acting mode is explicit, whatever the agent's default.
SAMPLED = ("-sampled", ("deterministic=false",))
DETERMINISTIC = ("-deterministic", ("deterministic=true",))
# (the discriminant finds a new phrasing's task as often as the study's nearest-task on CALVIN's
# held-out phrasings, and far more often on phrasings in the training set's style)
GROUNDED = ("-sampled-grounded", ("deterministic=false", "grounding=discriminant"))
DETERMINISTIC_GROUNDED = ("-deterministic-grounded", ("deterministic=true", "grounding=discriminant"))
TABLE3 = (("-table3-sampled", SAMPLED[1]), ("-table3-deterministic", DETERMINISTIC[1]))
AGENTS = {
    "lcbc": ("lcbc", {"checkpoint": "lcbc"}, (SAMPLED, DETERMINISTIC, GROUNDED)),
    # SuSIE first and grounded in its own best mode: deterministic (the old models: as good on
    # chains, better on Table 3); its chains take hours each, so the paper's rows come first
    "susie": ("susie", {"subgoal": "subgoal", "policy": "gcbc"}, (DETERMINISTIC, TABLE3[1], DETERMINISTIC_GROUNDED,
                                                                  SAMPLED, TABLE3[0])),
    "oracle-gcbc": ("oracle-gcbc", {"checkpoint": "oracle-gcbc"}, TABLE3),
    "moo": ("moo", {"checkpoint": "moo"}, (SAMPLED, DETERMINISTIC)),
}
CURVE_POLICIES = {"lcbc": "lcbc", "gcbc": "susie", "moo": "moo", "oracle-gcbc": "oracle-gcbc"}
# the paper's score of a curve's method, which the curve is read against: Table 1's average
# length (the sum of its rates) on chains, Table 3's average on Table 3 (MOO has neither)
_TABLE_1 = {method: sum(rates) for method, rates, _ in PAPER_TABLE_1}
_TABLE_3 = {method: average for method, _, average in PAPER_TABLE_3}
PAPER_SCORES = {("lcbc", "avg len"): _TABLE_1["LCBC"], ("susie", "avg len"): _TABLE_1["SuSIE"],
                ("oracle-gcbc", "success rate"): _TABLE_3["Oracle GCBC"], ("susie", "success rate"): _TABLE_3["SuSIE"]}


def parse_pairs(option: str, text: str, value_ok=lambda value: bool(value)) -> dict[str, str]:
    """``MODEL=VALUE,...`` as a dict; exits on a model not in :data:`MODELS` or a bad value."""
    pairs = {}
    for item in (i for i in text.split(",") if i):
        name, _, value = item.partition("=")
        if name not in MODELS or not value_ok(value):
            sys.exit(f"error: {option} {item!r}: expected MODEL=VALUE with MODEL among {list(MODELS)}")
        pairs[name] = value
    return pairs


class Agents:
    def __init__(self, args: argparse.Namespace):
        self.args, self.out = args, Path(args.out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.log, self.state_path = self.out / "agents.log", self.out / "agents.json"
        steps = {name: default for name, (_, _, default) in MODELS.items()}
        steps |= {name: int(n) for name, n in parse_pairs("--steps", args.steps, str.isdigit).items()}
        init = {name: str(Path(path).resolve()) for name, path in parse_pairs("--init-from", args.init_from).items()}
        if "subgoal" in init:
            sys.exit("error: --init-from: the subgoal model trains from scratch; only the policies take it")
        settings = {"data": str(Path(args.data).resolve()), "config": args.config, "steps": steps, "init_from": init,
                    "keep_every": args.keep_every, "chains": args.chains, "episodes": args.episodes,
                    "ep_len": args.ep_len}
        self.state = json.loads(self.state_path.read_text()) if self.state_path.exists() else {
            "settings": settings, "models": {}}
        if self.state["settings"] != settings:
            sys.exit(f"error: {self.state_path} was made with {self.state['settings']}; "
                     "use those settings or a new --out")
        write_json_atomic(self.state_path, self.state)  # the settings are fixed from the first start on
        self.steps, self.init_from = steps, init
        self.models_dir = Path(args.models_dir) if args.models_dir else self.out / "models"
        self.eval_dir = Path(args.eval_dir) if args.eval_dir else self.out / "eval"

    def train(self, name: str) -> Path:
        """The model ``name`` trained (its run's final model), then exported: the copy evaluated."""
        kind, flags, _ = MODELS[name]
        run_dir, steps = self.out / "runs" / name, self.steps[name]
        command = ["susie-bench", "train", kind, "--data", self.args.data, "--config", self.args.config,
                   "--steps", str(steps), "--keep-every", str(self.args.keep_every), "--out", str(run_dir),
                   "--no-progress", *flags]
        if name in self.init_from:
            command += ["--init-from", self.init_from[name]]
        model = final_model(run_dir, steps)
        if not model.is_dir():
            run(command + (["--resume"] if (run_dir / "run.json").exists() else []), self.log)
        self.state["models"][name] = {"command": shlex.join(command), "model": str(model)}
        write_json_atomic(self.state_path, self.state)
        return export(model, self.models_dir / f"{name}-{self.args.config}", self.log)

    def evaluation(self, method: str, suffix: str = "") -> str:
        return f"{method}-{self.args.config}-ABC-D{suffix}"

    def evaluate(self, method: str, models: dict[str, Path], suffix: str, kwargs: tuple[str, ...],
                 where: Path | None = None) -> Path:
        agent, options, _ = AGENTS[method]
        out = (where or self.eval_dir) / self.evaluation(method, suffix)
        if not complete(out / "results.json"):
            protocol = (["--protocol", "single-task", "--episodes", str(self.args.episodes)]
                        if suffix.startswith("-table3") else ["--num-chains", str(self.args.chains)])
            settings = [f"{option}={models[model]}" for option, model in options.items()] + list(kwargs)
            command = ["susie-bench", "run", "--agent", agent, "--env", "calvin-D", *protocol,
                       *(["--ep-len", str(self.args.ep_len)] if self.args.ep_len else []),
                       "--workers", str(self.args.workers), "--out", str(out), "--no-progress",
                       *(a for kw in settings for a in ("--agent-kwarg", kw))]
            run(command + (["--resume"] if out.exists() else []), self.log)
        return out

    def curve(self, policy: str, models: dict[str, Path]) -> None:
        """The policy's method evaluated at every kept checkpoint but the last (its main evaluation),
        in the method's first evaluation (Table 3 for Oracle GCBC, the chains otherwise), each
        checkpoint exported as the final one is (OUT/curve-models) and evaluated into OUT/eval."""
        method = CURVE_POLICIES[policy]
        suffix, kwargs = AGENTS[method][2][0]
        for model in sorted((self.out / "runs" / policy / "checkpoints").glob("[0-9]*/model")):
            step = int(model.parent.name)
            if step % self.args.keep_every == 0 and step != self.steps[policy]:
                exported = export(model, self.out / "curve-models" / f"{policy}-{self.args.config}-step{step}",
                                  self.log)
                self.evaluate(method, {**models, policy: exported}, f"{suffix}-step{step}", kwargs,
                              self.out / "eval")

    def curve_points(self, policy: str) -> list[tuple[int, float, float, float, str]]:
        """(samples seen, score, 95% low, high, what the score is) of the policy's curve: average
        length on chains, the mean success rate on Table 3."""
        method = CURVE_POLICIES[policy]
        suffix, _ = AGENTS[method][2][0]
        batch = json.loads((self.out / "runs" / policy / "run.json").read_text())["args"]["batch_size"]
        name = self.evaluation(method, suffix)
        runs = [(self.steps[policy], self.eval_dir / name)]
        runs += [(int(d.name.rpartition("-step")[2]), d) for d in (self.out / "eval").glob(f"{name}-step[0-9]*")]
        points = []
        for step, run_dir in runs:
            results = run_dir / "results.json"
            if not complete(results):
                continue
            records = [json.loads(line) for line in open(run_dir / "chains.jsonl")]
            if suffix.startswith("-table3"):  # equal episodes per task: the mean rate is the overall one
                key, successes = "success rate", sum(r["num_successes"] for r in records)
                score, (low, high) = successes / len(records), wilson_interval(successes, len(records))
            else:
                key, score, (low, high) = "avg len", summarize(records)["avg_seq_len"], intervals(records)["avg_seq_len"]
            points.append((step * batch, score, low, high, key))
        return sorted(points)

    def curve_outputs(self, policies: list[str]) -> None:
        """OUT/curve.md and OUT/curve.png of the policies' curves."""
        lines = ["| policy | method | samples seen | score | 95% CI |", "|---|---|---:|---:|---|"]
        curves, notes = {}, []
        for policy in policies:
            points = self.curve_points(policy)
            for samples, score, low, high, key in points:
                lines.append(f"| {policy} | {CURVE_POLICIES[policy]} ({key}) | {samples:,} | {score:.2f} | "
                             f"{low:.2f}-{high:.2f} |")
            if points:
                curves[f"{CURVE_POLICIES[policy]} ({points[0][4]})"] = [point[:4] for point in points]
            notes.extend(self.reach(policy, points))
        write_text_atomic(self.out / "curve.md", "\n".join(lines + ["", *notes]) + "\n")
        plot_curves(self.out / "curve.png", curves, f"score in D ({self.args.chains} chains)")

    def reach(self, policy: str, points: list[tuple[int, float, float, float, str]]) -> list[str]:
        """A note on where the curve's log-linear trend reaches the paper's score, in samples and
        in hours of this run's training rate (none below three points or without a paper score)."""
        method = CURVE_POLICIES[policy]
        target = PAPER_SCORES.get((method, points[0][4])) if points else None
        if target is None or len(points) < 3:
            return []
        a, b, samples = samples_to_reach([(p[0], p[1]) for p in points], target)
        trend = f"{policy}: score = {a:.2f} + {b:.3f} ln(samples) over {len(points)} points"
        if samples is None:
            return [f"{trend}: it does not rise, so more samples alone do not reach the paper's {target:.2f}."]
        with open(self.out / "runs" / policy / "metrics.csv") as f:
            rate = statistics.median(float(row["samples_per_s"]) for row in csv.DictReader(f))
        return [f"{trend}: the paper's {target:.2f} at about {samples:,.0f} samples, {samples / points[-1][0]:.1f}x "
                f"the last point's, about {samples / rate / 3600:,.0f} hours at this run's median {rate:.0f} "
                "samples/s (an extrapolation: an order of magnitude)."]

    def tables(self, runs: list[Path]) -> str:
        shown = subprocess.run(["susie-bench", "table", *(str(r / "results.json") for r in runs)],
                               capture_output=True, text=True, check=True).stdout
        write_text_atomic(self.out / "table.md", shown)
        columns = [(r.name, json.loads((r / "results.json").read_text())["task_info"]) for r in runs]
        write_text_atomic(self.out / "tasks.md", task_table(columns))
        return shown


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="the collection (CALVIN's layout: A, B, C training, D validation)")
    parser.add_argument("--out", required=True, help="the run's directory (new, or one to continue)")
    parser.add_argument("--config", default="cpu", help="the named config of every model (tiny: tests)")
    parser.add_argument("--steps", default="", help="MODEL=N,... over the defaults "
                        + ", ".join(f"{name}={steps}" for name, (_, _, steps) in MODELS.items()))
    parser.add_argument("--init-from", default="", help="MODEL=DIR,...: start a policy from these trained weights "
                        "of the same config (a model directory); the policies only")
    parser.add_argument("--models-dir", default=None, help="where the trained models are exported, as "
                        "<model>-<config> (default OUT/models; shipping: susie_bench/checkpoints)")
    parser.add_argument("--eval-dir", default=None, help="where the final evaluations go (default OUT/eval; "
                        "shipping: leaderboard)")
    parser.add_argument("--keep-every", type=int, default=10_000, help="steps between kept checkpoints (default 10000)")
    parser.add_argument("--methods", default=",".join(AGENTS),
                        help=f"comma-separated, in order (default {','.join(AGENTS)})")
    parser.add_argument("--curve", default="lcbc,gcbc", help="policies whose kept checkpoints are evaluated "
                        f"(default lcbc,gcbc; among {','.join(CURVE_POLICIES)})")
    parser.add_argument("--chains", type=int, default=100, help="evaluation chains in D (default 100)")
    parser.add_argument("--episodes", type=int, default=25, help="Table 3's episodes per task (default 25, the paper's)")
    parser.add_argument("--ep-len", type=int, default=None, help="steps per instruction (default: the protocol's)")
    parser.add_argument("--workers", type=int, default=2, help="evaluation workers (default 2)")
    args = parser.parse_args()
    methods = [m for m in args.methods.split(",") if m]
    curve = [c for c in args.curve.split(",") if c]
    unknown = [m for m in methods if m not in AGENTS] + [c for c in curve if c not in CURVE_POLICIES]
    if unknown:
        sys.exit(f"error: unknown methods or curve policies {unknown}")
    agents = Agents(args)
    needed = {model for method in methods for model in AGENTS[method][1].values()}
    models: dict[str, Path] = {}
    finals = []
    for name in (m for m in MODELS if m in needed):  # each method evaluated as soon as its models exist
        models[name] = agents.train(name)
        for method in methods:
            if name in AGENTS[method][1].values() and all(m in models for m in AGENTS[method][1].values()):
                finals += [agents.evaluate(method, models, suffix, kwargs) for suffix, kwargs in AGENTS[method][2]]
                for policy in (c for c in curve if CURVE_POLICIES[c] == method):  # its models all exist
                    agents.curve(policy, models)
    if curve:
        agents.curve_outputs([c for c in curve if c in models])
    print(agents.tables(finals))


if __name__ == "__main__":
    main()
