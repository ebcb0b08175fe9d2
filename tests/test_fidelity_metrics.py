"""The CALVIN-fidelity metrics (benchmarks/calvin_fidelity.py) on synthetic inputs: no reference
pack, no rendering."""

from __future__ import annotations

import numpy as np
import pytest

from susie_bench.envs.calvin import fidelity as F
from susie_bench.envs.calvin.transforms import euler_to_mat


def square(top: int, left: int, size: int, shape=(20, 20)) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[top:top + size, left:left + size] = True
    return m


def test_iou_and_centroid_of_synthetic_masks():
    a, b = square(0, 0, 4), square(0, 2, 4)  # 16 px each, overlap 8
    assert F.mask_iou(a, a) == 1.0
    assert F.mask_iou(a, b) == pytest.approx(8 / 24)
    assert F.mask_iou(a, square(10, 10, 4)) == 0.0
    assert F.mask_iou(np.zeros((5, 5), bool), np.zeros((5, 5), bool)) is None
    assert F.mask_centroid(square(2, 6, 3)) == (7.0, 3.0)  # (x = column, y = row)
    assert F.mask_centroid(np.zeros((5, 5), bool)) is None
    assert F.centroid_distance(square(0, 0, 4), square(3, 4, 4)) == pytest.approx(5.0)
    assert F.centroid_distance(a, np.zeros_like(a)) is None


def test_compare_masks_visibility():
    big, speck = square(0, 0, 4), square(10, 10, 1)
    both = F.compare_masks(big, big, min_px=4)
    assert both["iou"] == 1.0 and both["centroid_px"] == 0.0 and not both["one_sim_only"]
    one = F.compare_masks(big, speck, min_px=4)  # 1 px is below the visibility threshold
    assert one["one_sim_only"] and one["visible_calvin"] and not one["visible_ours"]
    assert one["iou"] is None and one["centroid_px"] is None
    neither = F.compare_masks(speck, np.zeros_like(speck), min_px=4)
    assert not neither["one_sim_only"] and neither["iou"] is None


def test_colour_classifier_on_shaded_block_pixels():
    shades = np.linspace(0.6, 0.94, 8) * 255
    blocks = {"red": (1, 0, 0), "blue": (0, 0, 1), "pink": (1, 0, 1)}
    for colour, albedo in blocks.items():
        img = np.round(shades[:, None] * np.array(albedo)).astype(np.uint8)[None]
        masks = F.classify_block_colours(img)
        assert masks[colour].all(), colour
        assert not any(masks[c].any() for c in blocks if c != colour), colour
    # Other things CALVIN renders: wood (A-D desk tops, dark drawer fronts), lit LED and bulb,
    # black button, grey handle, white robot, floor, the unlit lights.
    others = [(112, 64, 43), (229, 183, 129), (150, 101, 59), (155, 116, 77), (75, 43, 28), (69, 36, 20),
              (0, 239, 0), (153, 153, 0), (0, 0, 0), (60, 60, 60), (239, 239, 239), (208, 208, 208),
              (153, 153, 153), (30, 0, 0), (20, 0, 20)]
    masks = F.classify_block_colours(np.array(others, np.uint8)[None])
    assert not any(m.any() for m in masks.values())


def test_masks_from_segmentation():
    seg = np.array([[-1, 3, 3], [4, 7, -1]])
    masks = F.masks_from_segmentation(seg, {"red": [3], "blue": [4, 7], "pink": [9]})
    assert masks["red"].sum() == 2 and masks["blue"].sum() == 2 and not masks["pink"].any()


def test_ssim():
    pytest.importorskip("skimage")
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (40, 40, 3), dtype=np.uint8)
    assert F.ssim(img, img) == pytest.approx(1.0)
    smooth = np.broadcast_to(np.linspace(0, 255, 40)[None, :, None], (40, 40, 3)).astype(np.uint8)
    noisy = np.clip(smooth.astype(int) + rng.integers(-40, 40, smooth.shape), 0, 255).astype(np.uint8)
    assert F.ssim(smooth, noisy) < 0.5
    assert F.ssim(smooth, noisy) == pytest.approx(F.ssim(noisy, smooth))


def test_rotation_metrics():
    e = np.array([0.3, -0.2, 1.5])
    assert F.rotation_angle_deg(euler_to_mat(e), euler_to_mat(e)) == pytest.approx(0.0, abs=1e-6)
    assert F.rotation_angle_deg(euler_to_mat([0, 0, 0]), euler_to_mat([0, 0, 0.1])) == pytest.approx(
        np.degrees(0.1))
    # roll wrapping through +-pi is the same rotation
    assert F.rotation_angle_deg(euler_to_mat([np.pi - 0.01, 0, 0]),
                                euler_to_mat([-np.pi + 0.01, 0, 0])) == pytest.approx(np.degrees(0.02))
    a = np.zeros(15)
    b = a.copy()
    b[:3] = [0.003, 0.004, 0.0]
    b[5] = np.radians(2.0)
    b[6] = 0.01
    dev = F.robot_obs_deviation(a, b)
    assert dev["pos_mm"] == pytest.approx(5.0)
    assert dev["orn_deg"] == pytest.approx(2.0)
    assert dev["width_mm"] == pytest.approx(10.0)


def test_mean_and_worst_and_pictures():
    assert F.mean_and_worst([1.0, None, 3.0]) == (2.0, 3.0)
    assert F.mean_and_worst([0.5, 0.9], min) == (0.7, 0.5)
    assert F.mean_and_worst([None]) == (None, None)
    img = np.zeros((84, 84, 3), np.uint8)
    pic = F.side_by_side(img, img, scale=3)
    assert pic.shape == (252, 3 * 252 + 4, 3)
    assert F.side_by_side(img, None).shape == (84, 3 * 84 + 4, 3)
    sheet = F.contact_sheet([[pic, pic], [pic]])
    assert sheet.shape == (2 * 256 + 4, 2 * (pic.shape[1] + 4) + 4, 3)
