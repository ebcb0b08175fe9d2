"""Boxes in a camera image and MOO's mask channel, shared by the CALVIN and WidowX scenes
(:mod:`susie_bench.envs.calvin.segmentation`, :mod:`susie_bench.envs.widowx.segmentation` find
them in their own scenes).

A box is ``(x0, y0, x1, y1)`` in pixels of an image (x to the right, y down, pixel
``(col, row)`` covering ``[col, col + 1) x [row, row + 1)``, so ``x1`` and ``y1`` are exclusive
and the box's centre is ``((x0 + x1) / 2, (y0 + y1) / 2)``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

Box = tuple[float, float, float, float]  # x0, y0, x1, y1 in pixels; x1, y1 exclusive
OBJECT_VALUE, TARGET_VALUE = 1.0, 0.5  # MOO's mask values


def pixels_box(mask: np.ndarray, min_pixels: int = 1) -> Box | None:
    """The bounding box of a boolean (h, w) pixel mask, None under ``min_pixels`` pixels."""
    if int(mask.sum()) < min_pixels:
        return None
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)


def box_centre(box: Box) -> tuple[float, float]:
    x0, y0, x1, y1 = box
    return (x0 + x1) / 2, (y0 + y1) / 2


@dataclass(frozen=True)
class BoxNoise:
    """How often and how far an open-vocabulary detector errs, per role (the defaults of both
    agents.detection.PerturbedDetector at test time and data.moo at training time; why these
    rates: PerturbedDetector's docstring)."""

    miss_rate: float = 0.1
    wrong_object_rate: float = 0.05
    jitter: float = 0.1
    size_jitter: float = 0.2


def jittered_box(box: Box, noise: np.ndarray, jitter: float, size_jitter: float, width: int, height: int) -> Box | None:
    """``box`` with its centre moved by ``noise[:2] * jitter`` times its width and height and
    its sides scaled by ``exp(noise[2:] * size_jitter)``, clipped to the image; None if
    nothing of it is left (how a detector's box errs; ``noise`` is 4 standard normals)."""
    x0, y0, x1, y1 = box
    bw, bh = x1 - x0, y1 - y0
    cx = (x0 + x1) / 2 + noise[0] * jitter * bw
    cy = (y0 + y1) / 2 + noise[1] * jitter * bh
    bw, bh = bw * np.exp(noise[2] * size_jitter), bh * np.exp(noise[3] * size_jitter)
    x0, x1 = np.clip([cx - bw / 2, cx + bw / 2], 0, width)
    y0, y1 = np.clip([cy - bh / 2, cy + bh / 2], 0, height)
    if x1 <= x0 or y1 <= y0:
        return None
    return (float(x0), float(y0), float(x1), float(y1))


def mask_image(boxes: Mapping[str, Box | None] | Sequence[Box | None], size: int, source_size: int) -> np.ndarray:
    """MOO's mask channel, float32 (size, size): a square of side ``max(1, size // 24)`` of
    1.0 at the object box's centre and one of 0.5 at the target box's, zeros elsewhere (the
    object's drawn last, so it wins where they overlap). ``boxes`` is a detector's
    ``{"object", "target"}`` dict or an ``(object, target)`` pair, in pixels of an image of
    side ``source_size``; a square whose centre is near the border is moved inside."""
    object_box, target_box = (boxes["object"], boxes["target"]) if isinstance(boxes, Mapping) else boxes
    mask = np.zeros((size, size), dtype=np.float32)
    side = max(1, size // 24)
    scale = size / source_size
    for box, value in ((target_box, TARGET_VALUE), (object_box, OBJECT_VALUE)):
        if box is None:
            continue
        cx, cy = box_centre(box)
        col = int(np.clip(np.floor(cx * scale - side / 2 + 0.5), 0, size - side))
        row = int(np.clip(np.floor(cy * scale - side / 2 + 0.5), 0, size - side))
        mask[row:row + side, col:col + side] = value
    return mask
