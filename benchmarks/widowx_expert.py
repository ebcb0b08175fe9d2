"""Success rates of the scripted WidowX expert on the nine real-world tasks.

For every task: its ten protocol trials (the fixed placements every agent meets) and
``--random`` random placements (``env.reset(seed=k)``: every object uniform in its scene's
spawn region, the carrot in the sink), each under the protocol's rules (120 steps, success
tested after every step), once without natural variation (the deterministic expert) and once
with it (``variation=True``, the data collector's setting, seeded per episode).

    python benchmarks/widowx_expert.py                     # 9 tasks x (10 trials + 50 random) x 2
    python benchmarks/widowx_expert.py --tasks pepper_in_bowl --random 20 --variation on
    python benchmarks/widowx_expert.py --json results.json  # also write the numbers

A random placement that the env itself refuses to settle (rarely, one object's collision
shape pokes out of its bounding box into another's) is skipped and counted.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor

from susie_bench.experts.widowx import WidowXExpert, run_task
from susie_bench.envs.widowx.env import WidowXEnv
from susie_bench.tasks.widowx import TASK_NAMES, TASKS_BY_NAME, TRIAL_STEPS, TRIALS_PER_TASK, trial_layout


def task_rates(task_name: str, random: int, variation: bool) -> dict:
    task = TASKS_BY_NAME[task_name]
    env = WidowXEnv(task.scene, obs_mode="state")
    result = {"task": task_name, "variation": variation, "trial_failures": [], "random_failures": [],
              "random_skipped": 0}
    start = time.perf_counter()
    successes = 0
    for k in range(TRIALS_PER_TASK):
        env.reset(options={"layout": trial_layout(task_name, k)})
        ok, _ = run_task(env, WidowXExpert(seed=k, variation=variation), task, TRIAL_STEPS)
        successes += ok
        if not ok:
            result["trial_failures"].append(k)
    result["trials"] = [successes, TRIALS_PER_TASK]
    successes = done = 0
    seed = 0
    while done < random:
        try:
            env.reset(seed=seed)
        except ValueError:
            result["random_skipped"] += 1
            seed += 1
            continue
        ok, _ = run_task(env, WidowXExpert(seed=100_000 + seed, variation=variation), task, TRIAL_STEPS)
        successes += ok
        if not ok:
            result["random_failures"].append(seed)
        done += 1
        seed += 1
    result["random"] = [successes, random]
    result["seconds"] = round(time.perf_counter() - start, 1)
    env.close()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default="all", help="comma-separated task names, or 'all'")
    parser.add_argument("--random", type=int, default=50, help="random placements per task")
    parser.add_argument("--variation", choices=("off", "on", "both"), default="both")
    parser.add_argument("--workers", type=int, default=1, help="processes")
    parser.add_argument("--json", default=None, help="also write the results to this file")
    args = parser.parse_args()
    tasks = list(TASK_NAMES) if args.tasks == "all" else args.tasks.split(",")
    unknown = [t for t in tasks if t not in TASKS_BY_NAME]
    if unknown:
        parser.error(f"unknown tasks {unknown}; expected some of {list(TASK_NAMES)}")
    variations = {"off": [False], "on": [True], "both": [False, True]}[args.variation]
    jobs = [(task, args.random, vary) for vary in variations for task in tasks]
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(task_rates, *zip(*jobs)))
    print("| variation | scene | task | protocol trials | random placements | failed trials | failed random seeds |")
    print("|---|---|---|---:|---:|---|---|")
    for r in results:
        (ts, tn), (rs, rn) = r["trials"], r["random"]
        print(f"| {'on' if r['variation'] else 'off'} | {TASKS_BY_NAME[r['task']].scene} | {r['task']} | "
              f"{ts}/{tn} | {rs}/{rn} | {r['trial_failures'] or '-'} | {r['random_failures'] or '-'} |")
    skipped = sum(r["random_skipped"] for r in results)
    if skipped:
        print(f"\n{skipped} random placements were refused by the env and skipped")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
