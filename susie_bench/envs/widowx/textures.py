"""Procedural textures for the WidowX scenes (nothing is downloaded): wood, a gingham
tablecloth, tiles, a striped curtain, and a faint speckle for plastic and steel surfaces.

Each ``*_texture`` returns an (H, W, 3) uint8 image; :func:`add_material` turns one into a
MuJoCo material.
"""

from __future__ import annotations

import mujoco
import numpy as np

from susie_bench.envs.calvin.furniture import wood_texture
from susie_bench.envs.calvin.geometry import Wood

__all__ = ["Wood", "add_material", "brick_texture", "gingham_texture", "speckle_texture", "stripes_texture",
           "tile_texture", "wood_texture"]


def _image(colour: np.ndarray) -> np.ndarray:
    return np.clip(colour * 255, 0, 255).astype(np.uint8)


def gingham_texture(colour, background=(0.97, 0.97, 0.95), checks: int = 8, size: int = 256,
                    seed: int = 0) -> np.ndarray:
    """A gingham weave: bands of ``colour`` across both axes, full strength where they cross,
    half where one band lies over the background, with a faint thread noise."""
    rng = np.random.default_rng(seed)
    u = (np.arange(size) * checks // size) % 2
    band_rows, band_cols = u[:, None].astype(float), u[None, :].astype(float)
    weight = (band_rows + band_cols) / 2  # 0, 0.5 or 1
    colour, background = np.asarray(colour, float), np.asarray(background, float)
    image = (1 - weight[..., None]) * background + weight[..., None] * colour
    image *= 1 + 0.05 * rng.normal(size=(size, size, 1))
    return _image(image)


def tile_texture(colour, grout=(0.75, 0.75, 0.72), tiles: int = 4, size: int = 256, seed: int = 0) -> np.ndarray:
    """Square tiles of ``colour`` (each a little lighter or darker) between grout lines."""
    rng = np.random.default_rng(seed)
    cell = size // tiles
    shade = 1 + 0.04 * rng.normal(size=(tiles, tiles))
    image = np.asarray(colour, float)[None, None, :] * np.kron(shade, np.ones((cell, cell)))[..., None]
    lines = (np.arange(size) % cell) < max(2, cell // 24)
    image[lines, :] = grout
    image[:, lines] = grout
    return _image(image)


def brick_texture(colour, mortar=(0.78, 0.76, 0.72), rows: int = 8, size: int = 256, seed: int = 0) -> np.ndarray:
    """Bricks of ``colour`` (each a little lighter or darker) in running bond between mortar lines."""
    rng = np.random.default_rng(seed)
    row_height = size // rows
    brick_width = 2 * row_height
    image = np.empty((size, size, 3))
    colour, mortar = np.asarray(colour, float), np.asarray(mortar, float)
    for r in range(rows):
        offset = (r % 2) * brick_width // 2
        shades = 1 + 0.07 * rng.normal(size=size // brick_width + 2)
        cols = (np.arange(size) + offset) // brick_width
        image[r * row_height:(r + 1) * row_height] = colour * shades[cols][:, None]
    lines = max(2, row_height // 8)
    for r in range(rows):
        image[r * row_height:r * row_height + lines] = mortar
        offset = (r % 2) * brick_width // 2
        for c in range(-offset, size, brick_width):
            image[r * row_height:(r + 1) * row_height, max(0, c):max(0, c + lines)] = mortar
    image *= 1 + 0.03 * rng.normal(size=(size, size, 1))
    return _image(image)


def stripes_texture(colours, widths, size: int = 256, seed: int = 0) -> np.ndarray:
    """Vertical stripes (along the image's columns) cycling through ``colours``, each the
    matching fraction of ``widths`` of the period, with soft folds like a curtain's."""
    rng = np.random.default_rng(seed)
    widths = np.asarray(widths, float) / np.sum(widths)
    edges = np.cumsum(widths)
    x = np.linspace(0, 1, size, endpoint=False)
    index = np.searchsorted(edges, x, side="right")
    row = np.asarray(colours, float)[np.minimum(index, len(colours) - 1)]
    folds = 0.88 + 0.12 * np.cos(2 * np.pi * 6 * x + rng.uniform(0, 2 * np.pi))
    image = np.repeat((row * folds[:, None])[None], size, axis=0)
    return _image(image)


def speckle_texture(colour, amount: float = 0.04, size: int = 64, seed: int = 0) -> np.ndarray:
    """``colour`` with a faint per-texel noise (keeps large flat surfaces from looking painted)."""
    rng = np.random.default_rng(seed)
    image = np.asarray(colour, float)[None, None, :] * (1 + amount * rng.normal(size=(size, size, 1)))
    return _image(image)


def add_material(spec: mujoco.MjSpec, name: str, image: np.ndarray, repeat=(1.0, 1.0), uniform: bool = False,
                 specular: float = 0.1, shininess: float = 0.3) -> str:
    """A 2-d texture and a material showing it; ``uniform`` repeats it ``repeat`` times per metre,
    otherwise per face (or per mesh texture coordinate unit)."""
    texture = spec.add_texture(name=f"{name}_texture", type=mujoco.mjtTexture.mjTEXTURE_2D,
                               width=image.shape[1], height=image.shape[0], nchannel=3)
    texture.data = np.ascontiguousarray(image).tobytes()
    material = spec.add_material(name=name, texrepeat=list(repeat), texuniform=uniform, specular=specular,
                                 shininess=shininess)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture.name
    return name
