"""Render the docs' still of UniPi's plans: from each of a run's first plan films
(``susie-bench run --agent unipi ... --plans K`` writes them to ``OUT/plans/``), a few evenly
spaced moments side by side, the generated clip on the left of each, the real frames on the right.

    python scripts/render_unipi_plans.py leaderboard/unipi-cpu-ABC-D [--films 3] [--moments 4] [--out docs]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np


def read_frames(path: Path) -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    capture.release()
    if not frames:
        raise SystemExit(f"{path}: no frames could be read")
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a run directory with plans/*.mp4")
    parser.add_argument("--films", type=int, default=3, help="how many films, the first by name (default 3)")
    parser.add_argument("--moments", type=int, default=4, help="moments per film, evenly spaced (default 4)")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs")
    args = parser.parse_args()
    films = sorted((args.run / "plans").glob("*.mp4"))[:args.films]
    if not films:
        raise SystemExit(f"{args.run / 'plans'}: no plan films (run with --plans K)")
    columns = []
    for film in films:
        frames = read_frames(film)
        picks = np.linspace(0, len(frames) - 1, args.moments).astype(int)
        columns.append(np.concatenate([frames[i] for i in picks]))
        print(film.name)
    path = args.out / "unipi_plans_D.jpg"
    cv2.imwrite(str(path), np.concatenate(columns, axis=1), [cv2.IMWRITE_JPEG_QUALITY, 85])
    print(path)


if __name__ == "__main__":
    main()
