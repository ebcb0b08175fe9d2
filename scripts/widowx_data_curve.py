"""How much bridge-like data the WidowX agents need: success in scenes A, B and C against the
number of demonstrations (and training kitchens), one policy trained per data size.

    python scripts/widowx_data_curve.py --out runs/widowx-curve --sizes 400,1200,3600 --steps 6000

For each size N, in order: ``susie-bench collect --env bridge-like --trajectories N`` (the same
seed for every size, so the smaller sets are the larger ones' first trajectories; 96 px frames,
compressed) and a small validation split; ``susie-bench train KIND`` on it for ``--steps``
steps (the same for every size: what changes is the data); ``susie-bench run`` of the trained
policy in each scene on the protocol's trials (``--episodes``, 10 the paper's; more add further
placements drawn the same way), acting sampled as the CALVIN recipe study chose
(``--agent-kwargs``); and, as a control, the same policy on the first ``--placements`` validation
demonstrations' placements and tasks (held-out placements in the training kitchens: a policy
that fails in A-C but succeeds here has learnt the tasks and not carried them over). Every step
resumes after a kill, and what is done is recorded in ``OUT/curve.json``, so rerunning the
command picks up where it stopped. The table (``OUT/table.md``) gives each size's success per
scene and in the control, with 95% intervals.

With ``--curve-every K`` the training keeps its checkpoints at every multiple of K steps and each
is evaluated as the final one is (``OUT/eval/<size>-step<K>-<scene>``): success against steps as
well as against data, the lever to try when more data does not move it.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path
from typing import Any

from _commands import complete, final_model, run

from susie_bench.cli import agent_kwarg
from susie_bench.data.calvin_dataset import CalvinDataset
from susie_bench.evaluation.metrics import wilson_interval
from susie_bench.files import write_json_atomic, write_text_atomic

SCENES = ("A", "B", "C")
AGENTS = {"lcbc": "lcbc", "oracle-gcbc": "oracle-gcbc"}  # trainer kind -> agent


def collected(split_dir: Path) -> bool:
    manifest = split_dir / "collection.json"
    return manifest.exists() and bool(json.loads(manifest.read_text()).get("complete"))


def placements(agent_name: str, kwargs: dict[str, Any], split_dir: Path, count: int,
               ep_len: int) -> dict[str, list[int]]:
    """Successes and trials per task family of the agent on the first ``count`` demonstrations of a
    bridge-like split: each one's kitchen reset to its recorded placement, its instruction
    given, ``ep_len`` steps at most, success by its task's own test. Trial k's sampling is
    seeded with k, so the numbers repeat."""
    from susie_bench.agents import make_agent
    from susie_bench.envs.widowx.env import WidowXEnv
    from susie_bench.tasks.widowx import bridge

    records = CalvinDataset(split_dir.parent, split_dir.name).manifest["trajectories"]
    size = json.loads((split_dir / "collection.json").read_text())["config"]["image_size"]
    agent, envs, per_task = make_agent(agent_name, **kwargs), {}, {}
    try:
        for k, key in enumerate(sorted(records)[:count]):
            record = records[key]
            env = envs.get(record["scene"]) or envs.setdefault(record["scene"], WidowXEnv(
                record["scene"], obs_mode="rgb", image_size=size))
            obs, start = env.reset(options={"layout": record["layout"]})
            task = next(t for t in bridge.all_tasks(env.scene) if t.name == record["task"])
            agent.seed(k)
            agent.reset(record["instruction"])
            done = False
            for _ in range(ep_len):
                obs, _, _, _, info = env.step(agent.act(obs))
                if task.success(start, info):
                    done = True
                    break
            tally = per_task.setdefault(task.family, [0, 0])
            tally[0] += done
            tally[1] += 1
            print(f"  placement {k}: {record['scene']} {task.name}: {'success' if done else 'failure'}", flush=True)
    finally:
        for env in envs.values():
            env.close()
    return per_task


def rate(successes: int, trials: int) -> str:
    """A success rate with its 95% interval, as the table shows it."""
    if not trials:
        return "–"
    return "{:.2f} ({:.2f}–{:.2f})".format(successes / trials, *wilson_interval(successes, trials))


def evaluate(args: argparse.Namespace, model: Path, data: Path, tag: str, numbers: dict[str, Any],
             log: Path) -> None:
    """``model`` in each scene's trials (``OUT/eval/<tag>-<scene>``) and in the control, into
    ``numbers``; what is there already is kept."""
    settings = [kw for kw in args.agent_kwargs.split(",") if kw]
    for scene in SCENES:
        eval_dir = Path(args.out) / "eval" / f"{tag}-{scene}"
        if not complete(eval_dir / "results.json"):
            run(["susie-bench", "run", "--agent", AGENTS[args.kind], "--agent-kwarg", f"checkpoint={model}",
                 "--env", f"widowx-{scene}", "--episodes", str(args.episodes), "--ep-len", str(args.ep_len),
                 "--workers", str(args.workers), "--out", str(eval_dir), "--no-progress",
                 *(a for kw in settings for a in ("--agent-kwarg", kw)),
                 *(["--resume"] if eval_dir.exists() else [])], log)
        info = json.loads((eval_dir / "results.json").read_text())["task_info"]
        numbers[scene] = [sum(t["success"] for t in info.values()), sum(t["total"] for t in info.values())]
    if "placements" not in numbers:
        kwargs = {"checkpoint": str(model)} | dict(map(agent_kwarg, settings))
        print(f"$ control: {AGENTS[args.kind]} {model} on {args.placements} validation placements of {data}",
              flush=True)
        numbers["placements"] = placements(AGENTS[args.kind], kwargs, data / "validation", args.placements,
                                           args.ep_len)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="the curve's directory (new, or one to continue)")
    parser.add_argument("--sizes", default="400,1200,3600", help="demonstrations per point (default 400,1200,3600)")
    parser.add_argument("--scenes", type=int, default=16, help="training kitchens (default 16)")
    parser.add_argument("--val-trajectories", type=int, default=100, help="validation demonstrations (default 100)")
    parser.add_argument("--kind", default="lcbc", choices=sorted(AGENTS), help="the policy trained (default lcbc)")
    parser.add_argument("--config", default="cpu", help="its named config (tiny: tests)")
    parser.add_argument("--steps", type=int, default=6000, help="training steps at every size (default 6000)")
    parser.add_argument("--curve-every", type=int, default=0, help="also evaluate the checkpoints at every "
                        "multiple of N steps, kept for it (default: the final models only)")
    parser.add_argument("--train-flags", default="", help="more susie-bench train flags, one string (the recipe)")
    parser.add_argument("--agent-kwargs", default="deterministic=false",
                        help="--agent-kwarg settings of the evaluations, comma-separated (default: sampled acting, "
                             "as the CALVIN recipe study chose)")
    parser.add_argument("--placements", type=int, default=30, help="validation placements the control runs "
                        "(default 30)")
    parser.add_argument("--episodes", type=int, default=10, help="trials per task (default 10, the paper's)")
    parser.add_argument("--ep-len", type=int, default=120, help="steps per trial (default 120, the protocol's)")
    parser.add_argument("--image-size", type=int, default=96, help="collected frames' side (default 96)")
    parser.add_argument("--max-steps", type=int, default=None, help="collect: steps per demonstration at most "
                                                                    "(default: the collector's)")
    parser.add_argument("--workers", type=int, default=2, help="collection and evaluation workers (default 2)")
    args = parser.parse_args()
    sizes = sorted(int(n) for n in args.sizes.split(","))
    if args.curve_every and args.steps % args.curve_every:
        sys.exit(f"error: --curve-every {args.curve_every} does not divide --steps {args.steps}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log, state_path = out / "curve.log", out / "curve.json"
    settings = {k: v for k, v in vars(args).items() if k not in ("out", "workers")}
    state = json.loads(state_path.read_text()) if state_path.exists() else {"settings": settings, "points": {}}
    for added_later in ("placements", "curve_every"):  # older curves take these settings now
        state["settings"].setdefault(added_later, getattr(args, added_later))
    if state["settings"] != settings:
        sys.exit(f"error: {state_path} was made with {state['settings']}; use those settings or a new --out")

    for size in sizes:
        data = out / "data" / str(size)
        common = ["--env", "bridge-like", "--scenes", str(args.scenes), "--image-size", str(args.image_size),
                  "--compress", "--workers", str(args.workers), "--out", str(data),
                  *(["--max-steps", str(args.max_steps)] if args.max_steps else [])]
        for split, count in (("training", size), ("validation", args.val_trajectories)):
            if not collected(data / split):
                run(["susie-bench", "collect", *common, "--trajectories", str(count), "--split", split,
                     *(["--resume"] if (data / split).exists() else [])], log)
        run_dir = out / "runs" / str(size)
        keep = ["--keep-every", str(args.curve_every)] if args.curve_every else []
        train = ["susie-bench", "train", args.kind, "--data", str(data), "--config", args.config, "--steps",
                 str(args.steps), "--out", str(run_dir), "--no-progress", *keep, *shlex.split(args.train_flags)]
        if not final_model(run_dir, args.steps).is_dir():
            run(train + (["--resume"] if (run_dir / "run.json").exists() else []), log)
        point = state["points"].setdefault(str(size), {"train": shlex.join(train)})
        # the final model's numbers in the point itself, a kept checkpoint's under "at" (--curve-every)
        for steps in range(args.curve_every or args.steps, args.steps + 1, args.curve_every or args.steps):
            numbers = point if steps == args.steps else point.setdefault("at", {}).setdefault(str(steps), {})
            tag = str(size) if numbers is point else f"{size}-step{steps}"
            evaluate(args, final_model(run_dir, steps), data, tag, numbers, log)
            write_json_atomic(state_path, state)

    lines = [f"| demonstrations ({args.scenes} kitchens) | steps | " + " | ".join(f"scene {s}" for s in SCENES)
             + " | training kitchens, held-out placements |", "|---:|---:|" + "---:|" * (len(SCENES) + 1)]
    for size in sizes:
        point = state["points"][str(size)]
        for steps, numbers in sorted([(int(k), v) for k, v in point.get("at", {}).items()] + [(args.steps, point)]):
            cells = [rate(*numbers[scene]) for scene in SCENES]
            cells.append(rate(*(sum(t[i] for t in numbers["placements"].values()) for i in (0, 1))))
            lines.append(f"| {size} | {steps} | " + " | ".join(cells) + " |")
    table = "\n".join(lines) + "\n"
    write_text_atomic(out / "table.md", table)
    print(table)


if __name__ == "__main__":
    main()
