"""Chain videos: every frame captioned with the instruction and whether it has succeeded."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

FPS = 30  # CALVIN's control rate: one frame per action
MIN_WIDTH = 400  # frames are upscaled (by whole factors) to at least this, for legible text
BANNER_HEIGHT = 44
HOLD_FRAMES = 15  # a success or failure stays on screen half a second
WHITE, GREY, GREEN, RED = (255, 255, 255), (170, 170, 170), (60, 200, 60), (60, 60, 230)  # BGR
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _put_fitted(canvas: np.ndarray, text: str, origin: tuple[int, int], color: tuple[int, int, int]) -> None:
    """Draw ``text`` at ``origin``, shrinking the font (then cutting the text) to fit the width."""
    max_width = canvas.shape[1] - 2 * origin[0]
    scale = 0.5
    while scale > 0.3 and cv2.getTextSize(text, FONT, scale, 1)[0][0] > max_width:
        scale -= 0.05
    while len(text) > 4 and cv2.getTextSize(text, FONT, scale, 1)[0][0] > max_width:
        text = text[:-4] + "..."
    cv2.putText(canvas, text, origin, FONT, scale, color, 1, cv2.LINE_AA)


def annotate(frame_rgb: np.ndarray, caption: str, status: str, status_color: tuple[int, int, int]) -> np.ndarray:
    """The frame (RGB) upscaled under a banner with the caption and a status line; BGR out."""
    height, width = frame_rgb.shape[:2]
    factor = max(1, -(-MIN_WIDTH // width))
    image = cv2.resize(frame_rgb, (width * factor, height * factor), interpolation=cv2.INTER_NEAREST)
    canvas = np.zeros((BANNER_HEIGHT + image.shape[0], image.shape[1], 3), dtype=np.uint8)
    canvas[BANNER_HEIGHT:] = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    _put_fitted(canvas, caption, (6, 17), WHITE)
    _put_fitted(canvas, status, (6, 37), status_color)
    return canvas


class ChainVideo:
    """One chain's mp4 (mp4v codec), written to ``*.tmp.mp4`` and renamed when closed."""

    def __init__(self, path: Path) -> None:
        self.path = path
        # The extension must stay .mp4 for OpenCV to pick the container.
        self._tmp_path = path.with_name(path.stem + ".tmp.mp4")
        self._writer: cv2.VideoWriter | None = None

    def add(self, frame_rgb: np.ndarray, caption: str, status: str, status_color=GREY, repeat: int = 1) -> None:
        image = annotate(np.asarray(frame_rgb, dtype=np.uint8), caption, status, status_color)
        if self._writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            size = (image.shape[1], image.shape[0])
            self._writer = cv2.VideoWriter(str(self._tmp_path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, size)
            if not self._writer.isOpened():
                raise RuntimeError(f"OpenCV cannot write mp4v video to {self._tmp_path}")
        for _ in range(repeat):
            self._writer.write(image)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None
            os.replace(self._tmp_path, self.path)

    def abort(self) -> None:
        """Drop an unfinished video (its chain did not finish)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        self._tmp_path.unlink(missing_ok=True)
