"""Success rates of the scripted expert: every task in every scene, and CALVIN chains in D.

For each (task, scene) it draws ``--starts`` start states: one of CALVIN's 192 evaluation
starts from which the task can run (or, for tasks that need a held block or a block in the
drawer, one a short prefix of tasks away, which the expert performs first), turns it into a
physical start with ``initial_obs`` and lets the expert try the task under the evaluation's
rules (360 steps, success tested every step). Starts whose prefix failed are reported
separately and not counted. Then it runs ``--chains`` CALVIN chains in D through the real
evaluation harness.

    python benchmarks/scripted_expert.py                      # all tasks, A-D, 20 starts, 100 chains
    python benchmarks/scripted_expert.py --tasks open_drawer,stack_block --scenes D --starts 5 --chains 0
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import numpy as np

import susie_bench  # noqa: F401  (registers the envs)
from susie_bench.experts.calvin import ScriptedAgent, run_task, start_for_task
from susie_bench.tasks.calvin import TASK_NAMES, initial_obs


def task_rate(task: str, scene: str, starts: int, seed: int = 0) -> tuple[str, str, int, int, int]:
    """(task, scene, successes, attempts, prefix failures) over ``starts`` sampled starts."""
    env = gym.make(f"susie_bench/Calvin{scene}-v0", obs_mode="state").unwrapped
    successes = attempts = prefix_failures = 0
    for i in range(starts):
        rng = np.random.default_rng([seed, i])
        state, prefix = start_for_task(task, rng)
        env.reset(seed=i, options=initial_obs(state, scene, rng))
        agent = ScriptedAgent(seed=i)
        if not all(run_task(env, agent, step)[0] for step in prefix):
            prefix_failures += 1
            continue
        attempts += 1
        successes += run_task(env, agent, task)[0]
    env.close()
    return task, scene, successes, attempts, prefix_failures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default="all", help="comma-separated task names, or 'all'")
    parser.add_argument("--scenes", default="A,B,C,D", help="comma-separated scenes")
    parser.add_argument("--starts", type=int, default=20, help="sampled starts per task and scene")
    parser.add_argument("--chains", type=int, default=100, help="CALVIN chains in D (0: skip)")
    parser.add_argument("--workers", type=int, default=2, help="processes")
    args = parser.parse_args()
    tasks = list(TASK_NAMES) if args.tasks == "all" else args.tasks.split(",")
    scenes = args.scenes.split(",")
    unknown = [t for t in tasks if t not in TASK_NAMES]
    if unknown:
        parser.error(f"unknown tasks {unknown}")

    start = time.monotonic()
    jobs = [(task, scene, args.starts) for task in tasks for scene in scenes]
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(task_rate, *zip(*jobs)))
    table = {(task, scene): (ok, n, bad) for task, scene, ok, n, bad in results}

    print(f"scripted expert, {args.starts} starts per cell (success / attempts; "
          "* = starts lost to a failed prefix)")
    print(f"{'task':28s}" + "".join(f"{scene:>12s}" for scene in scenes))
    totals = {scene: [0, 0] for scene in scenes}
    for task in tasks:
        cells = []
        for scene in scenes:
            ok, n, bad = table[task, scene]
            totals[scene][0] += ok
            totals[scene][1] += n
            cell = f"{ok / n:.2f}" if n else "-"
            cells.append(f"{cell + (f' ({bad}*)' if bad else ''):>12s}")
        print(f"{task:28s}" + "".join(cells))
    print(f"{'all tasks':28s}" + "".join(f"{ok / max(n, 1):>12.3f}" for ok, n in totals.values()))
    print(f"per-task time: {time.monotonic() - start:.0f} s")

    if args.chains:
        from susie_bench.evaluation.harness import evaluate

        start = time.monotonic()
        result = evaluate("scripted", "calvin-D", args.chains, workers=args.workers, progress=False)
        rates = " ".join(f"{k}: {v:.2f}" for k, v in result.chain_sr.items())
        print(f"CALVIN chains in D ({args.chains}): {rates}; avg len {result.avg_seq_len:.2f} "
              f"({time.monotonic() - start:.0f} s)")


if __name__ == "__main__":
    main()
