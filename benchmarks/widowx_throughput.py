"""Env steps per second of the WidowX scenes beside CALVIN's, in one run, on one core.

    python benchmarks/widowx_throughput.py [--steps 300] [--repeats 3] [--calvin susie_bench/CalvinD-v0]

For each WidowX scene (A, B, C): ``obs_mode="state"`` and the 256 x 256 BridgeData camera
(``"rgb"``); for the CALVIN env: state and both of its cameras. Actions are random within a
third of the WidowX action box (the arm moving, the gripper opening and closing), seeded, the
same for every configuration; each figure is the median over ``--repeats`` runs from the same
reset. The process is pinned to one core (``--core``, the first this process may use) and
Mesa's software renderer to one thread (``LP_NUM_THREADS=1``, set before anything renders), so
every figure is one core's. Pinning matters: unpinned on an idle 2-core machine, the Python
thread and Mesa's rasteriser thread hop between the cores and the rgb rates fall by about a
third (WidowX B: 90 steps/s unpinned, 147 pinned, in one session).

Two rates are printed: per second of wall time, and per second of this process's CPU time.
On a machine busy with other work the wall rate falls with the share of the core the process
gets; the CPU rate stays close to what an idle core would give. The ratios compare the
WidowX scenes with the CALVIN env measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("LP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import susie_bench  # noqa: E402,F401  (registers the envs)
from susie_bench.envs import WIDOWX_ENV_IDS  # noqa: E402


def _actions(env: gym.Env, n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low / 3, high / 3, (n, 7)) if low[6] == 0 else rng.uniform(-0.5, 0.5, (n, 7))
    actions[:, 6] = np.where(rng.uniform(size=n) < 0.8, high[6], low[6])  # mostly open
    return actions


def rates(env_id: str, obs_mode: str, steps: int, repeats: int) -> tuple[float, float]:
    """Median (wall, CPU) steps/s over ``repeats`` runs of ``steps`` steps from one reset."""
    env = gym.make(env_id, obs_mode=obs_mode, max_episode_steps=None)
    actions = _actions(env, steps)
    wall, cpu = [], []
    for _ in range(repeats):
        env.reset(seed=0)
        env.step(actions[0])  # warm-up: the GL context is made on the first render
        w, c = time.perf_counter(), time.process_time()
        for a in actions:
            env.step(a)
        wall.append(steps / (time.perf_counter() - w))
        cpu.append(steps / (time.process_time() - c))
    env.close()
    return float(np.median(wall)), float(np.median(cpu))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--calvin", default="susie_bench/CalvinD-v0")
    parser.add_argument("--core", type=int, default=min(os.sched_getaffinity(0)),
                        help="the CPU core to run on (default: the first this process may use)")
    args = parser.parse_args()
    os.sched_setaffinity(0, {args.core})

    rows = {}
    for mode in ("state", "rgb"):
        rows[("CALVIN", mode)] = rates(args.calvin, mode, args.steps, args.repeats)
        for scene, env_id in WIDOWX_ENV_IDS.items():
            rows[(f"WidowX {scene}", mode)] = rates(env_id, mode, args.steps, args.repeats)
    print(f"{args.steps} steps per configuration, median of {args.repeats} runs, on core {args.core}, "
          f"LP_NUM_THREADS={os.environ['LP_NUM_THREADS']}")
    print(f"CALVIN: {args.calvin} (rgb: 200x200 static + 84x84 gripper camera); WidowX rgb: one 256x256 camera")
    print(f"{'env':10s} {'obs':6s} {'wall steps/s':>13s} {'CPU steps/s':>12s} {'vs CALVIN (CPU)':>16s}")
    for (name, mode), (wall, cpu) in rows.items():
        ratio = cpu / rows[("CALVIN", mode)][1]
        print(f"{name:10s} {mode:6s} {wall:13.1f} {cpu:12.1f} {ratio:15.2f}x")


if __name__ == "__main__":
    main()
