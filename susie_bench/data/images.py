"""The one image resize that data and agents share (torch-free).

Collections that store images below the camera's resolution, datasets that read CALVIN's own
200 px files for a smaller model, and agents that feed the env's frames to that model all
resize with :func:`resize_rgb`, so a model sees at test time exactly the pixels it trained on.
"""

from __future__ import annotations

import cv2
import numpy as np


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
