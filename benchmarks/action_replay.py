"""Replay recorded CALVIN action sequences in susie_bench and print how far the TCP and gripper
drift from CALVIN's recorded ``robot_obs``.

The input is a JSON file of sequences recorded in calvin_env (github mees/calvin_env): a
``start`` with ``robot_obs`` and ``scene_obs_susie_order``, and ``sequences`` of
``{name: {"actions": [[7] * T], "robot_obs": [[15] * (T + 1)]}}``. Per sequence it prints the
largest TCP position error (mm), orientation error (deg, angle between the two rotations) and
gripper width error (mm) over all steps.

    python benchmarks/action_replay.py recorded_actions.json [--verbose]
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np

import susie_bench  # noqa: F401
from susie_bench.envs.calvin.transforms import euler_to_mat


def replay(env, start: dict, actions) -> np.ndarray:
    """robot_obs after reset and after every action, shape (T + 1, 15)."""
    obs, _ = env.reset(options={"robot_obs": start["robot_obs"], "scene_obs": start["scene_obs_susie_order"]})
    out = [obs["robot_obs"]]
    for action in actions:
        obs, *_ = env.step(np.asarray(action, dtype=float))
        out.append(obs["robot_obs"])
    return np.array(out)


def errors(ours: np.ndarray, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per step: position error (mm), orientation error (deg), width error (mm)."""
    pos = 1000 * np.linalg.norm(ours[:, :3] - ref[:, :3], axis=1)
    orn = []
    for a, b in zip(ours[:, 3:6], ref[:, 3:6]):
        rel = euler_to_mat(a).T @ euler_to_mat(b)
        orn.append(np.degrees(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1))))
    width = 1000 * np.abs(ours[:, 6] - ref[:, 6])
    return pos, np.array(orn), width


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", help="JSON file of recorded sequences")
    parser.add_argument("--verbose", action="store_true", help="per-step errors and widths too")
    args = parser.parse_args()
    with open(args.path) as f:
        data = json.load(f)
    env = gym.make(f"susie_bench/Calvin{data['start'].get('scene', 'D')}-v0", obs_mode="state").unwrapped
    print(f"{'sequence':32s} {'pos mm':>7s} {'orn deg':>8s} {'width mm':>9s}")
    for name, seq in data["sequences"].items():
        ours = replay(env, data["start"], seq["actions"])
        pos, orn, width = errors(ours, np.asarray(seq["robot_obs"], dtype=float))
        print(f"{name:32s} {pos.max():7.1f} {orn.max():8.2f} {width.max():9.1f}")
        if args.verbose:
            print("  pos  ", np.round(pos, 1).tolist())
            print("  orn  ", np.round(orn, 2).tolist())
            print("  width", np.round(ours[:, 6], 3).tolist())
    env.close()


if __name__ == "__main__":
    main()
