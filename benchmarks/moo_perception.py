"""MOO perception speed: (a) ms per ground-truth detection (one segmentation render for both
entities) next to ms per env step with images, at each static image size; (b) frames/s of the
training-time boxes pass over a freshly collected split.

    python benchmarks/moo_perception.py [--env calvin-D] [--sizes 200 96] [--calls 100] [--frames 1000]

The detection runs on states the scripted expert visits, with a block as the object and the
drawer as the target (a generic "block" also reads the env's contacts to pick one).
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from susie_bench.agents.detection import GroundTruthDetector
from susie_bench.data.boxes import build_boxes
from susie_bench.data.calvin_dataset import CalvinDataset
from susie_bench.collection.calvin import CollectConfig, collect_split, parse_scene
from susie_bench.envs.calvin.env import CalvinEnv
from susie_bench.tasks.calvin.entities import extract_entities


def detection_ms(scene: str, size: int, calls: int) -> tuple[float, float]:
    """(ms per GroundTruthDetector.boxes call, ms per env step with both cameras)."""
    env = CalvinEnv(scene, static_size=size)
    detector = GroundTruthDetector()
    entities = extract_entities("put the block you are holding in the drawer")
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    detector.boxes(obs, env, entities)  # the GL context is made on first use
    step_time = detect_time = 0.0
    for _ in range(calls):
        start = time.perf_counter()
        obs, *_ = env.step(rng.uniform(-1, 1, 7))
        step_time += time.perf_counter() - start
        start = time.perf_counter()
        detector.boxes(obs, env, entities)
        detect_time += time.perf_counter() - start
    detector.close()
    env.close()
    return 1e3 * detect_time / calls, 1e3 * step_time / calls


def boxes_rate(scene: str, frames: int) -> tuple[int, float]:
    """(frames in language windows, frames/s of build_boxes) on a new collection."""
    with tempfile.TemporaryDirectory() as root:
        config = CollectConfig(split="training", parts=((scene, frames),), seed=0, episode_len=frames, coverage=1.0)
        collect_split(root, config, workers=1, progress=False)
        ds = CalvinDataset(root, "training")
        start = time.perf_counter()
        boxes = build_boxes(ds, progress=False)
        return len(boxes), len(boxes) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="calvin-D")
    parser.add_argument("--sizes", type=int, nargs="+", default=[200, 96])
    parser.add_argument("--calls", type=int, default=100)
    parser.add_argument("--frames", type=int, default=1000)
    args = parser.parse_args()
    scene = parse_scene(args.env)
    for size in args.sizes:
        detect, step = detection_ms(scene, size, args.calls)
        print(f"static {size}px: ground-truth detection {detect:.1f} ms/call, env step {step:.1f} ms")
    rows, rate = boxes_rate(scene, args.frames)
    print(f"boxes pass: {rows} window frames at {rate:.0f} frames/s")


if __name__ == "__main__":
    main()
