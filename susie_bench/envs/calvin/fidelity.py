"""Metrics for comparing susie_bench's CALVIN envs with CALVIN itself (see
``benchmarks/calvin_fidelity.py``): block masks from CALVIN's renders, mask IoU and centroid
distance, whole-image SSIM, pose deviations between two ``robot_obs`` vectors, and the
side-by-side images a person looks at. Plain numpy (+ OpenCV for drawing); no GL, no torch.

CALVIN's blocks are untextured pure red (1, 0, 0), blue (0, 0, 1) and magenta (1, 0, 1), which
its TinyRenderer shades to 0.60-0.94 x albedo with no anti-aliasing: a block pixel has one or
two channels at (about) zero and the others equal and bright. Nothing else in CALVIN's scenes
looks like that (the wood has every channel well above zero, the lit LED is pure green, the lit
lightbulb yellow, the button black), so the blocks are found by colour alone.
"""

from __future__ import annotations

import numpy as np

from susie_bench.envs.calvin.transforms import euler_to_mat, rotation_error

BLOCK_COLOURS = ("red", "blue", "pink")
# Colour classifier thresholds (0-255 scale). The darkest block face CALVIN renders is
# 0.60 x 255 = 153; MIN_BRIGHT leaves room for darker shading or resampling at the edges.
MIN_BRIGHT = 90.0
MAX_DARK_FRACTION = 0.2  # the "off" channels are at most this fraction of the "on" ones
MAX_ON_IMBALANCE = 0.15  # magenta: |r - b| at most this fraction of max(r, b)
# A block counts as visible in an image if its mask has at least this many pixels (a 4 cm block
# covers about 100 px of the static camera's 200 x 200 image near the desk's centre; 4 px is
# a corner peeking out from behind the robot or the door).
MIN_VISIBLE_PX = {"static": 4, "gripper": 4}


# -- masks -------------------------------------------------------------------------------------
def classify_block_colours(rgb: np.ndarray) -> dict[str, np.ndarray]:
    """CALVIN render (H x W x 3, RGB uint8) -> {"red", "blue", "pink"}: boolean H x W masks."""
    img = np.asarray(rgb, dtype=np.float32)[..., :3]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    red = (r >= MIN_BRIGHT) & (g <= MAX_DARK_FRACTION * r) & (b <= MAX_DARK_FRACTION * r)
    blue = (b >= MIN_BRIGHT) & (r <= MAX_DARK_FRACTION * b) & (g <= MAX_DARK_FRACTION * b)
    on = np.minimum(r, b)
    pink = (
        (on >= MIN_BRIGHT) & (g <= MAX_DARK_FRACTION * on)
        & (np.abs(r - b) <= MAX_ON_IMBALANCE * np.maximum(r, b))
    )
    return {"red": red, "blue": blue, "pink": pink}


def masks_from_segmentation(seg_ids: np.ndarray, geom_ids: dict[str, list[int]]) -> dict[str, np.ndarray]:
    """MuJoCo segmentation (H x W object ids of geoms, -1 = background) -> {name: mask}, a
    pixel belonging to ``name`` if its geom id is one of ``geom_ids[name]``."""
    return {name: np.isin(seg_ids, ids) for name, ids in geom_ids.items()}


def mask_centroid(mask: np.ndarray) -> tuple[float, float] | None:
    """(x, y) = (column, row) mean of the mask's pixels, or None for an empty mask."""
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        return None
    return float(cols.mean()), float(rows.mean())


def centroid_distance(a: np.ndarray, b: np.ndarray) -> float | None:
    """Euclidean distance in pixels between the two masks' centroids (None if either is empty)."""
    ca, cb = mask_centroid(a), mask_centroid(b)
    if ca is None or cb is None:
        return None
    return float(np.hypot(ca[0] - cb[0], ca[1] - cb[1]))


def mask_iou(a: np.ndarray, b: np.ndarray) -> float | None:
    """Intersection over union of two boolean masks (None if both are empty)."""
    union = np.logical_or(a, b).sum()
    if union == 0:
        return None
    return float(np.logical_and(a, b).sum() / union)


def compare_masks(reference: np.ndarray, ours: np.ndarray, min_px: int) -> dict:
    """One block in one image: pixel counts, visibility (>= ``min_px`` px) in each simulator,
    and, when both show it, centroid distance (px) and IoU. ``one_sim_only`` marks a block
    that only one of the two shows."""
    n_ref, n_ours = int(reference.sum()), int(ours.sum())
    vis_ref, vis_ours = n_ref >= min_px, n_ours >= min_px
    both = vis_ref and vis_ours
    return {
        "px_calvin": n_ref,
        "px_ours": n_ours,
        "visible_calvin": vis_ref,
        "visible_ours": vis_ours,
        "one_sim_only": vis_ref != vis_ours,
        "centroid_px": centroid_distance(reference, ours) if both else None,
        "iou": mask_iou(reference, ours) if both else None,
    }


# -- whole image -------------------------------------------------------------------------------
def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Structural similarity of two RGB uint8 images (scikit-image's ``structural_similarity``
    with its defaults: 7 x 7 uniform window, per channel, averaged; data range 255)."""
    try:
        from skimage.metrics import structural_similarity
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("SSIM needs scikit-image: pip install 'susie_bench[bench]'") from err
    return float(structural_similarity(np.asarray(a), np.asarray(b), channel_axis=-1, data_range=255))


# -- poses -------------------------------------------------------------------------------------
def rotation_angle_deg(ra: np.ndarray, rb: np.ndarray) -> float:
    """Geodesic angle (degrees) between two rotation matrices."""
    return float(np.degrees(np.linalg.norm(rotation_error(ra, rb))))


def robot_obs_deviation(ours, reference) -> dict[str, float]:
    """TCP position (mm), TCP orientation (deg, geodesic) and gripper width (mm) deviation
    between two 15-d ``robot_obs`` vectors."""
    ours, reference = np.asarray(ours, float), np.asarray(reference, float)
    return {
        "pos_mm": float(np.linalg.norm(ours[:3] - reference[:3]) * 1e3),
        "orn_deg": rotation_angle_deg(euler_to_mat(ours[3:6]), euler_to_mat(reference[3:6])),
        "width_mm": float(abs(ours[6] - reference[6]) * 1e3),
    }


# -- summaries ---------------------------------------------------------------------------------
def mean_and_worst(values, worst=max) -> tuple[float | None, float | None]:
    """(mean, worst) of the values that are not None; (None, None) if there are none."""
    vals = [v for v in values if v is not None]
    if not vals:
        return None, None
    return float(np.mean(vals)), float(worst(vals))


# -- pictures ----------------------------------------------------------------------------------
def _label(img: np.ndarray, text: str) -> np.ndarray:
    import cv2

    out = img.copy()
    scale = 0.35 if img.shape[1] < 150 else 0.45
    cv2.putText(out, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 0), 1, cv2.LINE_AA)
    return out


def side_by_side(reference: np.ndarray, ours: np.ndarray | None, scale: int = 1,
                 title: str = "") -> np.ndarray:
    """RGB image CALVIN | ours | |CALVIN - ours| (x``scale``, nearest neighbour). ``ours`` None
    (a state our env rejected) gives a grey panel and no difference."""
    ref = np.asarray(reference, np.uint8)[..., :3]
    if ours is None:
        ours_img = np.full_like(ref, 128)
        diff = np.zeros_like(ref)
    else:
        ours_img = np.asarray(ours, np.uint8)[..., :3]
        diff = np.abs(ref.astype(np.int16) - ours_img.astype(np.int16)).astype(np.uint8)
    panels = [np.kron(p, np.ones((scale, scale, 1), np.uint8)) for p in (ref, ours_img, diff)]
    names = [f"CALVIN {title}".strip(), "ours" if ours is not None else "ours: reset failed", "|diff|"]
    gap = np.full((panels[0].shape[0], 2, 3), 255, np.uint8)
    row = [_label(panels[0], names[0]), gap, _label(panels[1], names[1]), gap, _label(panels[2], names[2])]
    return np.concatenate(row, axis=1)


def contact_sheet(rows: list[list[np.ndarray]], pad: int = 4) -> np.ndarray:
    """Tile images (rows of equal-sized RGB images) with white padding."""
    h = max(im.shape[0] for row in rows for im in row)
    w = max(im.shape[1] for row in rows for im in row)
    sheet = np.full((len(rows) * (h + pad) + pad, max(len(r) for r in rows) * (w + pad) + pad, 3), 255, np.uint8)
    for i, row in enumerate(rows):
        for j, im in enumerate(row):
            y, x = pad + i * (h + pad), pad + j * (w + pad)
            sheet[y:y + im.shape[0], x:x + im.shape[1]] = im
    return sheet
