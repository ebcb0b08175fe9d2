"""The one image resize that data and agents share (torch-free).

Collections that store images below the camera's resolution, datasets that read CALVIN's own
200 px files for a smaller model, and agents that feed the env's frames to that model all
resize with :func:`resize_rgb`, so a model sees at test time exactly the pixels it trained on.
"""

from __future__ import annotations

import cv2
import numpy as np

from susie_bench.files import atomic_path


def resize_rgb(image: np.ndarray, size: int) -> np.ndarray:
    """A square uint8 ``(H, W, 3)`` image (or a stack ``(..., H, W, 3)``) resized to
    ``size x size`` by area averaging (no aliasing when shrinking); returned as is when it
    already has that size."""
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim < 3 or image.shape[-1] != 3:
        raise ValueError(f"expected uint8 images of shape (..., H, W, 3), got {image.dtype} {image.shape}")
    if size < 1:
        raise ValueError(f"size must be >= 1, got {size}")
    if image.shape[-3:-1] == (size, size):
        return image
    if image.ndim > 3:
        flat = image.reshape(-1, *image.shape[-3:])
        return np.stack([resize_rgb(frame, size) for frame in flat]).reshape(*image.shape[:-3], size, size, 3)
    return cv2.resize(image, (size, size), interpolation=cv2.INTER_AREA)


def rmse(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Root mean squared difference of two images in their own units (0-255 for uint8), over
    every value or, with a boolean ``mask`` (H, W), over the masked pixels (NaN if none)."""
    err = (a.astype(np.float64) - b.astype(np.float64)) ** 2
    if mask is not None:
        if not mask.any():
            return float("nan")
        err = err[mask]
    return float(np.sqrt(err.mean()))


def labelled_grid(rows: list[list[np.ndarray]], tile: int, labels: list[list[str]] | None = None,
                  header: str | None = None, label_height: int = 16) -> np.ndarray:
    """uint8 RGB images laid out as rows of ``tile`` x ``tile`` cells (each resized with
    nearest-neighbour so pixels stay visible), a caption strip above each cell (``labels``,
    same shape as ``rows``) and an optional header line; empty cells stay white."""
    n_cols = max((len(r) for r in rows), default=0)
    top = label_height + 4 if header else 0
    cell_h = tile + (label_height if labels else 0)
    canvas = np.full((top + len(rows) * cell_h, max(n_cols, 1) * tile, 3), 255, np.uint8)
    if header:
        _put_text(canvas, header, (3, label_height - 3), tile * n_cols - 6)
    for r, row in enumerate(rows):
        for c, image in enumerate(row):
            y, x = top + r * cell_h + (label_height if labels else 0), c * tile
            image = np.asarray(image, dtype=np.uint8)
            canvas[y:y + tile, x:x + tile] = cv2.resize(image, (tile, tile), interpolation=cv2.INTER_NEAREST)
            if labels and labels[r][c]:
                _put_text(canvas, labels[r][c], (x + 2, y - 4), tile - 4)
    return canvas


def _put_text(canvas: np.ndarray, text: str, origin: tuple[int, int], width: int) -> None:
    """Black text at ``origin``, the font shrunk (then the text cut) to fit ``width`` pixels."""
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.4
    while scale > 0.25 and cv2.getTextSize(text, font, scale, 1)[0][0] > width:
        scale -= 0.05
    while len(text) > 4 and cv2.getTextSize(text, font, scale, 1)[0][0] > width:
        text = text[:-4] + "..."
    cv2.putText(canvas, text, origin, font, scale, (0, 0, 0), 1, cv2.LINE_AA)


def write_png(path, image: np.ndarray) -> None:
    """An RGB uint8 image as a PNG, written atomically."""
    with atomic_path(path, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(np.asarray(image, dtype=np.uint8), cv2.COLOR_RGB2BGR)):
            raise OSError(f"cannot write {tmp}")
