"""Throughput of the evaluation harness with one and more workers: chains/minute, steps/s.

The random agent (the default) fails every instruction after ``ep_len`` steps, so a chain is
``ep_len`` steps (a success now and then adds a little) and CALVIN's 1000 chains are about 360k
env steps. Runs the chains with each worker count, prints wall time, chains/minute (and
/hour) and steps/second, and the wall time a full 1000-chain run would take at that rate;
``--num-chains`` runs a smaller sample. ``--agent`` times another agent (the scripted expert,
LCBC, SuSIE), with the harness's default threads per worker (the cores shared among the
workers) unless ``--threads`` says otherwise.

    python benchmarks/eval_throughput.py                        # the full 1000 chains, 1 and 2 workers, 3 rounds
    python benchmarks/eval_throughput.py --num-chains 50 --workers 1 2 4
    python benchmarks/eval_throughput.py --num-chains 20 --repeats 5   # 1, 2, 1, 2, ...: median ratio
    python benchmarks/eval_throughput.py --agent lcbc --num-chains 16 --repeats 2
    python benchmarks/eval_throughput.py --agent susie --num-chains 4 --ep-len 60 --repeats 1

Single runs of each worker count swing (1.2x to 2.8x for 2 workers over 1 on a busy machine), so
``--repeats`` interleaves the worker counts round by round and reports the median of the
per-round wall-time ratios.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from susie_bench.evaluation import evaluate

FULL_RUN_CHAINS = 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-chains", type=int, default=FULL_RUN_CHAINS)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=3,
                        help="rounds (default 3); each runs every worker count once, in turn (1, 2, 1, 2, ...)")
    parser.add_argument("--env", default="calvin-D")
    parser.add_argument("--ep-len", type=int, default=360)
    parser.add_argument("--agent", default="random")
    parser.add_argument("--threads", type=int, default=None,
                        help="threads per worker (default: the harness's, cores / workers)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args()

    print(f"{args.agent} agent, {args.env}, {args.num_chains} chains, ep_len {args.ep_len}, {os.cpu_count()} CPUs, "
          f"{args.repeats} round(s)")
    walls: dict[int, list[float]] = {workers: [] for workers in args.workers}
    steps_of: dict[int, int] = {}
    threads_of: dict[int, int | None] = {}
    reference = None
    with tempfile.TemporaryDirectory() as tmp:
        # Interleaved rounds: a slow spell of the machine (other load, clock changes) then hits
        # every worker count alike instead of one of them, so the per-round ratios agree.
        for round_no in range(args.repeats):
            for workers in args.workers:
                start = time.perf_counter()
                result = evaluate(args.agent, args.env, args.num_chains, ep_len=args.ep_len, workers=workers,
                                  threads=args.threads,
                                  out_dir=Path(tmp) / f"round{round_no}_workers{workers}",
                                  progress=not args.no_progress)
                walls[workers].append(time.perf_counter() - start)
                steps_of[workers] = sum(s["steps"] for chain in result.chains for s in chain["subtasks"])
                threads_of[workers] = result.results["threads_per_worker"]
                if reference is None:
                    reference = result
                elif result.chains != reference.chains:
                    changed = result.results["source_sha256"] != reference.results["source_sha256"]
                    raise SystemExit(
                        f"workers={workers} gave different chain records than workers={args.workers[0]}"
                        + (" (susie_bench's sources changed between the two runs)" if changed else "")
                    )

    print(f"\n| workers | threads each | chains | steps | wall (s), median | wall (s), each round | chains/hour | steps/s "
          f"| est. {FULL_RUN_CHAINS}-chain wall (min) |")
    print("|---:|---:|---:|---:|---:|---|---:|---:|---:|")
    for workers in args.workers:
        wall, steps = statistics.median(walls[workers]), steps_of[workers]
        per_minute = args.num_chains / wall * 60
        each = ", ".join(f"{w:.1f}" for w in walls[workers])
        threads = threads_of[workers] or "all"
        print(f"| {workers} | {threads} | {args.num_chains} | {steps} | {wall:.1f} | {each} | {per_minute * 60:.0f} "
              f"| {steps / wall:.0f} | {FULL_RUN_CHAINS / per_minute:.1f} |")
    if len(args.workers) > 1:
        base = args.workers[0]
        for workers in args.workers[1:]:
            # the ratio within each round (its runs were back to back), then the median over rounds
            ratios = [b / w for b, w in zip(walls[base], walls[workers])]
            print(f"\nspeed-up of {workers} over {base} worker(s): median {statistics.median(ratios):.2f}x "
                  f"(rounds: {', '.join(f'{r:.2f}x' for r in ratios)})")
        print("records identical across worker counts and rounds: yes")


if __name__ == "__main__":
    main()
