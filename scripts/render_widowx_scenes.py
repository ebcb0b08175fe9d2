"""Render the docs' pictures of the WidowX scenes: each scene at trial 0 of its first task,
the robot at home, through the BridgeData camera at half its 640 x 480 resolution.

    python scripts/render_widowx_scenes.py [--out docs]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
from PIL import Image

import susie_bench  # noqa: F401  (registers the envs)
from susie_bench.envs import WIDOWX_ENV_IDS
from susie_bench.tasks import widowx


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs")
    args = parser.parse_args()
    for scene, env_id in WIDOWX_ENV_IDS.items():
        env = gym.make(env_id, obs_mode="state", render_mode="rgb_array", render_size=(240, 320))
        task = widowx.scene_tasks(scene)[0]
        env.reset(options=widowx.initial_obs(widowx.trial_start(task, 0), scene))
        path = args.out / f"widowx_scene_{scene}.png"
        Image.fromarray(env.render()).save(path, optimize=True)
        env.close()
        print(f"{path}: scene {scene}, trial 0 of {task}")


if __name__ == "__main__":
    main()
