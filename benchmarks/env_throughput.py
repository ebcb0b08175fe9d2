"""Env steps per second of the CALVIN envs: (a) both cameras at CALVIN's sizes, one process;
(b) obs_mode="state"; (c) N processes through gymnasium's AsyncVectorEnv (both cameras).

    python benchmarks/env_throughput.py [--steps 1000] [--env susie_bench/CalvinD-v0] [--workers 2]

Actions are random in [-0.5, 0.5] (arm moving, gripper toggling now and then), seeded, the same
for every configuration; single-process figures are the median of ``--repeats`` runs. For the
ratio to CALVIN itself, measured beside it in the same run, see ``calvin_side_by_side.py``.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import susie_bench  # noqa: F401  (registers the envs)

def actions(n: int, num_envs: int | None = None) -> np.ndarray:
    rng = np.random.default_rng(0)
    shape = (n, 7) if num_envs is None else (n, num_envs, 7)
    a = rng.uniform(-0.5, 0.5, shape)
    a[..., 6] = np.where(rng.uniform(size=shape[:-1]) < 0.9, 1.0, -1.0)
    return a


def single(env_id: str, obs_mode: str, steps: int, repeats: int) -> float:
    """Median steps/s over ``repeats`` runs of ``steps`` steps, each from the same reset."""
    env = gym.make(env_id, obs_mode=obs_mode)
    acts = actions(steps)
    rates = []
    for _ in range(repeats):
        env.reset(seed=0)
        env.step(acts[0])  # warm-up (GL context on first render)
        start = time.perf_counter()
        for a in acts:
            env.step(a)
        rates.append(steps / (time.perf_counter() - start))
    env.close()
    return float(np.median(rates))


def vector(env_id: str, workers: int, steps: int) -> float:
    envs = gym.make_vec(env_id, num_envs=workers, vectorization_mode="async",
                        vector_kwargs={"context": "spawn"})  # this process already rendered
    envs.reset(seed=0)
    acts = actions(steps // workers, workers)
    for a in acts[:5]:
        envs.step(a)
    start = time.perf_counter()
    for a in acts:
        envs.step(a)
    elapsed = time.perf_counter() - start
    envs.close()
    return len(acts) * workers / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="susie_bench/CalvinD-v0")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3, help="median of this many runs (noisy machines)")
    args = parser.parse_args()

    rgb = single(args.env, "rgb", args.steps, args.repeats)
    state = single(args.env, "state", args.steps, args.repeats)
    vec = vector(args.env, args.workers, args.steps)
    print(f"{args.env}, {args.steps} steps per configuration, median of {args.repeats} runs")
    print(f"(a) rgb_static 200x200 + rgb_gripper 84x84, 1 process: {rgb:8.1f} steps/s")
    print(f"(b) obs_mode='state', 1 process:                      {state:8.1f} steps/s")
    print(f"(c) both cameras, AsyncVectorEnv x{args.workers}:               {vec:8.1f} steps/s "
          f"({vec / rgb:4.2f}x one process)")


if __name__ == "__main__":
    main()
