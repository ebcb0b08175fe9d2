"""Where a WidowX scene's objects appear in its camera image: ground-truth boxes from MuJoCo's
segmentation rendering (for MOO's object masks; :mod:`susie_bench.tasks.widowx.entities` says
which instruction names which object).

    locator = ObjectLocator(env.model, size=256)
    boxes = locator.boxes(env, ["eggplant", "pot"])   # {"eggplant": box, "pot": box}, one render

Boxes (:mod:`susie_bench.envs.boxes`) are in pixels of the camera's image at ``size`` (the
env's ``image_size``, rendered by the same camera, so a box lies on the pixels of
``obs["rgb_static"]``). A box bounds the object's *visible* pixels (its drawn geoms; a part
hidden behind the arm or in a pot is left out); fewer than ``min_pixels`` of them give None.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import mujoco
import numpy as np

from susie_bench.envs.base import image_size_hw
from susie_bench.envs.boxes import Box, pixels_box
from susie_bench.envs.rendering import SegmentationRenderer
from susie_bench.envs.widowx.scene import CAMERA


class ObjectLocator:
    """Ground-truth boxes of a WidowX model's objects (free bodies named as in
    :data:`~susie_bench.envs.widowx.objects.OBJECTS`) in its camera's image.

    Holds an offscreen GL context of its own, made on first use. ``env`` arguments are an
    unwrapped :class:`~susie_bench.envs.widowx.env.WidowXEnv` built on this model."""

    def __init__(self, model: mujoco.MjModel, size: int | tuple[int, int] = 256, min_pixels: int = 1):
        self.model = model
        self.size = image_size_hw(size)
        self.min_pixels = int(min_pixels)
        self._renderer: SegmentationRenderer | None = None
        self._body_of_geom = np.concatenate([[-1], model.geom_bodyid])  # indexed by geom id + 1

    def segment(self, env: Any) -> np.ndarray:
        """(h, w) int32 model geom id seen at each pixel, -1 for none."""
        if env.model is not self.model:
            raise ValueError("this ObjectLocator was built for another env's model")
        if self._renderer is None:
            self._renderer = SegmentationRenderer(self.model, CAMERA, *self.size)
        return self._renderer.render(env.data)

    def boxes(self, env: Any, names: Iterable[str | None]) -> dict[str, Box | None]:
        """The box of each named object (None names are skipped), from one render."""
        names = [name for name in names if name is not None]
        body_ids = {}
        for name in names:
            body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
            if body < 0:
                raise ValueError(f"no object {name!r} in this scene")
            body_ids[name] = body
        if not names:
            return {}
        bodies = self._body_of_geom[self.segment(env) + 1]
        return {name: pixels_box(bodies == body, self.min_pixels) for name, body in body_ids.items()}

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
