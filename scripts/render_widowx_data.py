"""Render the docs' pictures of the WidowX training data: the 16 bridge-like training scenes
(each at ``reset(seed=0)``, through its camera, 128 x 128) and five frames of three video clips.

    python scripts/render_widowx_data.py [--out docs]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image

from susie_bench.collection.bridge import BridgeConfig, seeds
from susie_bench.envs.widowx.env import WidowXEnv
from susie_bench.envs.widowx.hand import record_clip
from susie_bench.envs.widowx.training_scenes import SCENE_COUNT


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs")
    args = parser.parse_args()
    images = []
    for k in range(SCENE_COUNT):
        env = WidowXEnv(f"bridge-{k}", image_size=128)
        images.append(env.reset(seed=0)[0]["rgb_static"])
        env.close()
    grid = np.concatenate([np.concatenate(images[r * 8:(r + 1) * 8], axis=1) for r in range(SCENE_COUNT // 8)])
    path = args.out / "widowx_training_scenes.png"
    Image.fromarray(grid).save(path, optimize=True)
    print(path)
    config = BridgeConfig(kind="video", image_size=128, max_steps=40)
    rows = []
    for index in range(3):
        frames, record = record_clip(config, index, 0, seeds(config, index, 0))
        picks = np.linspace(0, len(frames) - 1, 5).astype(int)
        rows.append(np.concatenate([frames[i]["rgb_static"] for i in picks], axis=1))
        print(f"clip {index}: {record['instruction']}")
    path = args.out / "widowx_video_clips.png"
    Image.fromarray(np.concatenate(rows)).save(path, optimize=True)
    print(path)


if __name__ == "__main__":
    main()
