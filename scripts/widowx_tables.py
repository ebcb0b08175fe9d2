"""The paper's real-world tables with learned agents: every method of Tables 2-4 trained on one
bridge-like collection (and the video clips), then run in scenes A, B and C.

    python scripts/widowx_tables.py --data data/bridge --clips data/video --out runs/widowx-tables

Trains, each with ``susie-bench train ... --config cpu`` and resuming after a kill: SuSIE's
goal-conditioned policy (``gcbc``), SuSIE's subgoal model twice (robot data with the clips;
robot data only, Table 4), LCBC, MOO, Oracle GCBC, UniPi's video and inverse-dynamics models.
As soon as a method's models exist, it runs ``susie-bench run`` for the method in every scene, on
the models as they ship (exported to fp16 into ``--models-dir`` as ``<model>-widowx-<config>``)
and acting as the CALVIN recipe study chose (the policies sampled, SuSIE's deterministic;
``--agent-kwargs`` adds to it): the protocol's 10 fixed trials per task
(``<eval-dir>/<method>-widowx-<scene>``, the leaderboard's names) and, with ``--more-episodes
N``, N trials per task (``...-<N>``: the fixed 10 and further placements drawn the same way), so
a ranking does not rest on ten coin flips. ``OUT/tables.md`` and ``.tex`` are ``susie-bench
table`` of the 10-trial runs (Tables 2, 3 and 4, the paper's rows beside ours, 95% intervals),
``OUT/tables-N.md`` of the N-trial ones. Everything done is recorded (``OUT/tables.json``), so
rerunning the command picks up where it stopped.

Shipping is the same command from the repository's root with ``--models-dir
susie_bench/checkpoints --eval-dir leaderboard``: the runs are then leaderboard entries whose
commands name the shipped models by their paths in the repository.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

from _commands import complete, export, final_model, run

from susie_bench.files import write_json_atomic, write_text_atomic

SCENES = ("A", "B", "C")
# model -> (train kind, extra flags, steps option); the subgoal model twice, as Table 4. Trained in
# this order, each method run as soon as its models exist, so that the paper's claims (SuSIE
# against LCBC and MOO, the clips' gain) are measured first when the study spans sessions.
MODELS = {
    "gcbc": ("gcbc", (), "policy_steps"),
    "subgoal-clips": ("subgoal", ("--clips", "{clips}"), "subgoal_steps"),
    "subgoal-robot": ("subgoal", (), "subgoal_steps"),
    "lcbc": ("lcbc", (), "policy_steps"),
    "moo": ("moo", (), "policy_steps"),
    "oracle-gcbc": ("oracle-gcbc", (), "policy_steps"),
    "video": ("video", (), "video_steps"),
    "inverse-dynamics": ("inverse-dynamics", (), "inverse_steps"),
}
# leaderboard method -> (agent, --agent-kwarg name -> model, acting): the acting the CALVIN recipe
# study chose, the policies sampled (a deterministic one stalls) and SuSIE's deterministic (there it
# did as well on chains and better on Table 3); UniPi has no such choice.
SAMPLED = ("deterministic=false",)
AGENTS = {
    "lcbc": ("lcbc", {"checkpoint": "lcbc"}, SAMPLED),
    "moo": ("moo", {"checkpoint": "moo"}, SAMPLED),
    "oracle-gcbc": ("oracle-gcbc", {"checkpoint": "oracle-gcbc"}, SAMPLED),
    "susie": ("susie", {"subgoal": "subgoal-clips", "policy": "gcbc"}, ("deterministic=true",)),
    "susie-robot-only": ("susie", {"subgoal": "subgoal-robot", "policy": "gcbc"}, ("deterministic=true",)),
    "unipi": ("unipi", {"video": "video", "inverse_dynamics": "inverse-dynamics"}, ()),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="a bridge-like collection (susie-bench collect --env bridge-like)")
    parser.add_argument("--clips", required=True, help="video clips (susie-bench collect --env video)")
    parser.add_argument("--out", required=True, help="the study's directory (new, or one to continue)")
    parser.add_argument("--config", default="cpu", help="the named config of every model (tiny: tests)")
    parser.add_argument("--policy-steps", type=int, default=20_000, help="LCBC, MOO, Oracle GCBC, gcbc (default 20000)")
    parser.add_argument("--subgoal-steps", type=int, default=10_000, help="both subgoal models (default 10000)")
    parser.add_argument("--video-steps", type=int, default=5_000, help="UniPi's video model (default 5000)")
    parser.add_argument("--inverse-steps", type=int, default=5_000, help="UniPi's inverse dynamics (default 5000)")
    parser.add_argument("--train-flags", default="", help="more flags for the policies' training, one string (the recipe)")
    parser.add_argument("--agent-kwargs", default="", help="more --agent-kwarg settings for every agent, comma-separated")
    parser.add_argument("--models-dir", default=None, help="where the trained models are exported, as "
                        "<model>-widowx-<config> (default OUT/models; shipping: susie_bench/checkpoints)")
    parser.add_argument("--eval-dir", default=None, help="where the runs go (default OUT/eval; shipping: leaderboard)")
    parser.add_argument("--more-episodes", type=int, default=0, help="also run N trials per task (default: none)")
    parser.add_argument("--methods", default=",".join(AGENTS), help=f"comma-separated (default {','.join(AGENTS)})")
    parser.add_argument("--ep-len", type=int, default=None, help="steps per trial (default: the protocol's 120)")
    parser.add_argument("--workers", type=int, default=2, help="evaluation workers (default 2)")
    args = parser.parse_args()
    methods = [m for m in args.methods.split(",") if m]
    unknown = [m for m in methods if m not in AGENTS]
    if unknown:
        sys.exit(f"error: unknown methods {unknown}; expected among {list(AGENTS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log, state_path = out / "tables.log", out / "tables.json"
    settings = {k: str(Path(v).resolve()) if k in ("data", "clips") else v for k, v in vars(args).items()
                if k not in ("out", "workers", "methods", "more_episodes", "models_dir", "eval_dir")}
    state = json.loads(state_path.read_text()) if state_path.exists() else {"settings": settings, "models": {}}
    if state["settings"] != settings:
        sys.exit(f"error: {state_path} was made with {state['settings']}; use those settings or a new --out")

    models_dir = Path(args.models_dir) if args.models_dir else out / "models"
    eval_root = Path(args.eval_dir) if args.eval_dir else out / "eval"
    needed = {model for method in methods for model in AGENTS[method][1].values()}
    extra = [kw for kw in args.agent_kwargs.split(",") if kw]
    trials = ((None, ""), *(((args.more_episodes, f"-{args.more_episodes}"),) if args.more_episodes else ()))
    models: dict[str, Path] = {}
    runs: dict[str, dict[str, list[Path]]] = {}  # method -> "" (the 10 fixed trials) or "-N" -> results.json files

    def evaluate(method: str) -> None:
        agent, kwargs, acting = AGENTS[method]
        agent_kwargs = [f"{option}={models[model]}" for option, model in kwargs.items()] + list(acting) + extra
        for episodes, suffix in trials:  # every scene's fixed trials first
            for scene in SCENES:
                eval_dir = eval_root / f"{method}-widowx-{scene}{suffix}"
                if not complete(eval_dir / "results.json"):
                    command = ["susie-bench", "run", "--agent", agent, "--env", f"widowx-{scene}", "--workers",
                               str(args.workers), "--out", str(eval_dir), "--no-progress",
                               *(["--episodes", str(episodes)] if episodes else []),
                               *(["--ep-len", str(args.ep_len)] if args.ep_len else []),
                               *(a for kw in agent_kwargs for a in ("--agent-kwarg", kw))]
                    run(command + (["--resume"] if eval_dir.exists() else []), log)
                runs.setdefault(method, {}).setdefault(suffix, []).append(eval_dir / "results.json")

    for name in (m for m in MODELS if m in needed):
        kind, flags, steps_option = MODELS[name]
        steps, run_dir = getattr(args, steps_option), out / "runs" / name
        flags = [flag.format(clips=args.clips) for flag in flags]
        if kind in ("lcbc", "moo", "oracle-gcbc", "gcbc"):
            flags += shlex.split(args.train_flags)
        train = ["susie-bench", "train", kind, "--data", args.data, "--config", args.config, "--steps", str(steps),
                 "--out", str(run_dir), "--no-progress", *flags]
        trained = final_model(run_dir, steps)
        if not trained.is_dir():
            run(train + (["--resume"] if (run_dir / "run.json").exists() else []), log)
        models[name] = export(trained, models_dir / f"{name}-widowx-{args.config}", log)
        state["models"][name] = {"command": shlex.join(train), "model": str(trained), "exported": str(models[name])}
        write_json_atomic(state_path, state)
        for method in methods:
            if method not in runs and all(model in models for model in AGENTS[method][1].values()):
                evaluate(method)

    for _, suffix in trials:
        paths = [path for method in methods for path in runs[method][suffix]]
        for fmt, extension in (("markdown", "md"), ("latex", "tex")):
            shown = subprocess.run(["susie-bench", "table", *map(str, paths), "--format", fmt],
                                   capture_output=True, text=True, check=True).stdout
            write_text_atomic(out / f"tables{suffix}.{extension}", shown)
            if fmt == "markdown":
                print(shown)


if __name__ == "__main__":
    main()
