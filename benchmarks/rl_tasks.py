"""PPO (stable-baselines3) from state observations on a few single CALVIN tasks: the success
rate of the deterministic policy every ``--eval-every`` steps, per task.

    python benchmarks/rl_tasks.py [--tasks open_drawer turn_on_led move_slider_left]
        [--scene D] [--steps 60000] [--eval-every 15000] [--eval-episodes 5]
        [--episode-steps 360] [--seed 0] [--csv OUT.csv]

Each task trains one PPO agent (MLP policy on the flattened ``robot_obs`` + ``scene_obs``,
SB3's default hyper-parameters, one env, one torch thread) in ``susie_bench/CalvinTask-v0``:
sparse reward 1 on success, CALVIN's starts where the task applies. The default budget is
sized to a few minutes per task on a 2-core CPU; at that budget from a sparse reward and no
demonstrations the success rate is usually 0 (CALVIN's tasks are learned from play data, not
from scratch). The "train" column counts the successful training episodes seen so far, which
shows whether exploration ever hits the reward. Step 0 is the untrained policy.
"""

from __future__ import annotations

import argparse
import csv
import time

import gymnasium as gym
import numpy as np
import torch
from gymnasium.wrappers import FlattenObservation
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

import susie_bench  # noqa: F401  (registers the envs)
from susie_bench.tasks import CALVIN_TASK_ENV_ID

DEFAULT_TASKS = ("open_drawer", "turn_on_led", "move_slider_left")


def make_env(task: str, scene: str, episode_steps: int) -> gym.Env:
    env = gym.make(CALVIN_TASK_ENV_ID, task=task, scene=scene, obs_mode="state",
                   max_episode_steps=episode_steps)
    return FlattenObservation(env)


def evaluate(model: PPO, env: gym.Env, episodes: int, seed: int) -> tuple[float, float]:
    """(success rate, mean episode length) of the deterministic policy over ``episodes``."""
    successes, lengths = 0, []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        for t in range(1, 10**6):
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                successes += bool(terminated)
                lengths.append(t)
                break
    return successes / episodes, float(np.mean(lengths))


class Curve(BaseCallback):
    """Evaluate every ``every`` steps; count successful training episodes."""

    def __init__(self, task, eval_env, every, episodes, seed, rows, start):
        super().__init__()
        self.task, self.eval_env, self.every, self.episodes = task, eval_env, every, episodes
        self.seed, self.rows, self.start = seed, rows, start
        self.train_successes = 0
        self.next_eval = every

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done and info.get("success"):
                self.train_successes += 1
        if self.num_timesteps >= self.next_eval:
            self.next_eval += self.every
            self.record()
        return True

    def record(self) -> None:
        rate, length = evaluate(self.model, self.eval_env, self.episodes, self.seed)
        row = {"task": self.task, "step": self.num_timesteps, "success_rate": rate,
               "mean_length": length, "train_successes": self.train_successes,
               "wall_s": round(time.perf_counter() - self.start, 1)}
        self.rows.append(row)
        print(f"  {self.task:<18} {row['step']:>8} {rate:>8.2f} {length:>8.0f} "
              f"{row['train_successes']:>6} {row['wall_s']:>8.1f}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS))
    parser.add_argument("--scene", default="D")
    parser.add_argument("--steps", type=int, default=60_000, help="training env steps per task")
    parser.add_argument("--eval-every", type=int, default=15_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--episode-steps", type=int, default=360, help="step limit (CALVIN's 360)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--csv", help="write the curve here")
    args = parser.parse_args()
    torch.set_num_threads(1)

    rows: list[dict] = []
    print(f"PPO, state observations, scene {args.scene}, {args.steps} steps per task, "
          f"{args.eval_episodes} eval episodes every {args.eval_every} steps "
          f"(step limit {args.episode_steps})")
    print(f"  {'task':<18} {'step':>8} {'success':>8} {'ep_len':>8} {'train':>6} {'wall_s':>8}")
    for task in args.tasks:
        start = time.perf_counter()
        env, eval_env = (make_env(task, args.scene, args.episode_steps) for _ in range(2))
        env.reset(seed=args.seed)
        model = PPO("MlpPolicy", env, seed=args.seed, device="cpu", verbose=0)
        curve = Curve(task, eval_env, args.eval_every, args.eval_episodes, 10_000 + args.seed, rows, start)
        curve.init_callback(model)
        curve.record()  # step 0: the untrained policy
        model.learn(total_timesteps=args.steps, callback=curve)
        if rows[-1]["step"] < args.steps:  # PPO rolls out whole batches: the last one may overshoot
            curve.record()
        env.close()
        eval_env.close()
    print("final success rate per task: " + ", ".join(
        f"{task} {max((r for r in rows if r['task'] == task), key=lambda r: r['step'])['success_rate']:.2f}"
        for task in args.tasks))
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        print(f"wrote {args.csv}")


if __name__ == "__main__":
    main()
