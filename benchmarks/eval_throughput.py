"""Throughput of the evaluation harness: the random agent on CALVIN D.

The random agent fails every instruction after ``ep_len`` steps, so a chain is ``ep_len`` steps
(a success now and then adds a little) and CALVIN's 1000 chains are about 360k env steps. Runs
the chains with each worker count, prints wall time, chains/minute and steps/second, and the
wall time a full 1000-chain run would take at that rate; ``--num-chains`` runs a smaller sample.

    python benchmarks/eval_throughput.py                        # the full 1000 chains, 1 and 2 workers
    python benchmarks/eval_throughput.py --num-chains 50 --workers 1 2 4
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from susie_bench.evaluation import evaluate

FULL_RUN_CHAINS = 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--num-chains", type=int, default=FULL_RUN_CHAINS)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--env", default="calvin-D")
    parser.add_argument("--ep-len", type=int, default=360)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args()

    print(f"random agent, {args.env}, {args.num_chains} chains, ep_len {args.ep_len}, {os.cpu_count()} CPUs")
    rows, reference = [], None
    with tempfile.TemporaryDirectory() as tmp:
        for workers in args.workers:
            start = time.perf_counter()
            result = evaluate("random", args.env, args.num_chains, ep_len=args.ep_len, workers=workers,
                              out_dir=Path(tmp) / f"workers{workers}", progress=not args.no_progress)
            wall = time.perf_counter() - start
            steps = sum(s["steps"] for chain in result.chains for s in chain["subtasks"])
            rows.append((workers, wall, steps))
            if reference is None:
                reference = result
            elif result.chains != reference.chains:
                changed = result.results["source_sha256"] != reference.results["source_sha256"]
                raise SystemExit(
                    f"workers={workers} gave different chain records than workers={args.workers[0]}"
                    + (" (susie_bench's sources changed between the two runs)" if changed else "")
                )

    print(f"\n| workers | chains | steps | wall (s) | chains/min | steps/s | est. {FULL_RUN_CHAINS}-chain wall (min) |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for workers, wall, steps in rows:
        per_minute = args.num_chains / wall * 60
        print(f"| {workers} | {args.num_chains} | {steps} | {wall:.1f} | {per_minute:.1f} | {steps / wall:.0f} "
              f"| {FULL_RUN_CHAINS / per_minute:.1f} |")
    if len(rows) > 1:
        print("\nrecords identical across worker counts: yes")


if __name__ == "__main__":
    main()
