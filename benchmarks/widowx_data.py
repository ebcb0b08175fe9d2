"""Speed and disk of the WidowX data collections: bridge-like demonstrations and video clips.

Collects ``--count`` robot trajectories and ``--count`` video clips (256 x 256 images unless
``--image-size``) into a temporary directory, uncompressed and with ``--compress`` (zlib),
with ``--workers`` processes, and prints frames, wall seconds and MB per 1000 frames (the
index files included; the language encoder's start-up and the first run's one-off work, a
placement grid per training scene and object, done before timing).

    python benchmarks/widowx_data.py [--count 25] [--workers 1] [--image-size 256]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from susie_bench.collection.bridge import BridgeConfig, collect
from susie_bench.data.calvin_dataset import CalvinDataset
from susie_bench.text_encoder import embed


def measure(kind: str, count: int, workers: int, image_size: int, compress: bool) -> dict:
    with tempfile.TemporaryDirectory() as root:
        config = BridgeConfig(kind=kind, count=count, image_size=image_size, compress=compress,
                              max_steps=120 if kind == "robot" else 40)
        start = time.perf_counter()
        split = collect(root, config, workers=workers, progress=False)
        seconds = time.perf_counter() - start
        frames = len(CalvinDataset(root, config.split))
        size = sum(p.stat().st_size for p in Path(split).rglob("*") if p.is_file())
    return {"kind": kind, "compress": compress, "frames": frames, "seconds": seconds,
            "s_per_1000": 1000 * seconds / frames, "mb_per_1000": size / frames / 1000}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--count", type=int, default=25, help="trajectories (and clips) per measurement")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--image-size", type=int, default=256)
    args = parser.parse_args()
    embed(["warm up the encoder"])  # its one-off load is not the collection's
    for kind in ("robot", "video"):  # nor are the one-off costs of a first run in a process (the
        measure(kind, 2, args.workers, args.image_size, False)  # placement grids of the 16 scenes)
    print("| data | compressed | frames | wall s | s per 1000 frames | MB per 1000 frames |")
    print("|---|---|---:|---:|---:|---:|")
    for kind in ("robot", "video"):
        for compress in (False, True):
            r = measure(kind, args.count, args.workers, args.image_size, compress)
            print(f"| {kind} | {'yes' if compress else 'no'} | {r['frames']} | {r['seconds']:.0f} | "
                  f"{r['s_per_1000']:.0f} | {r['mb_per_1000']:.0f} |")


if __name__ == "__main__":
    main()
