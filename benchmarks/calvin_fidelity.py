"""How closely susie_bench's CALVIN envs reproduce CALVIN: images and blocks at CALVIN's states,
and the robot's motion under CALVIN's recorded action sequences.

    python benchmarks/calvin_fidelity.py --reference DIR [--out OUT] [--settle-steps 30]

``--reference DIR`` is a CALVIN reference pack: states, renders and action traces measured from
calvin_env (github mees/calvin_env). It holds ``states.json`` (5 states per scene with
``robot_obs`` and ``scene_obs`` in susie_bench's block order), ``images/{scene}_{k}_static.png``
(200 x 200) and ``images/{scene}_{k}_gripper.png`` (84 x 84) rendered by CALVIN at those states,
and ``actions.json`` (action sequences in scene D with CALVIN's ``robot_obs`` after every step).

Images. Each state is set with ``env.reset(options={"robot_obs": ..., "scene_obs": ...})`` (a
state whose reset raises is reported as failed) and the observation's ``rgb_static`` and
``rgb_gripper`` are compared with CALVIN's renders of the same state:

* block masks: CALVIN's by colour (its blocks are pure red, blue and magenta, shaded but
  untextured: :func:`susie_bench.envs.calvin.fidelity.classify_block_colours`); ours exact, from
  MuJoCo's segmentation rendering of the block bodies' geoms with the env's own cameras and
  image sizes;
* per block, where both simulators show it (>= ``MIN_VISIBLE_PX`` pixels, 4 in either camera):
  centroid distance (px) and mask IoU; a block that only one simulator shows is counted instead;
* whole-image structural similarity (SSIM, scikit-image, 7 x 7 window, per channel);
* physical validity as a side note: the largest distance any block moves in ``--settle-steps``
  steps that hold the robot still (after the images are taken).

Actions. From the pack's start state each recorded sequence is replayed with ``env.step``
(relative actions) and ``robot_obs`` is compared with CALVIN's after every step (and after the
reset): the largest TCP position deviation (mm), TCP orientation deviation (deg, the geodesic
angle between the rotations of the two ``robot_obs[3:6]`` euler triples) and gripper width
deviation (mm, ``robot_obs[6]``) over the sequence.

A summary line checks the targets: centroids within 2 px and IoU >= 0.7 for every block both
simulators show, no block shown by one simulator only, TCP within 10 mm and 3 deg and the gripper
width within 5 mm over every sequence. ``--out OUT`` writes ``results.json`` (every number),
``{scene}_{k}_{camera}.png`` (CALVIN | ours | absolute difference; gripper images upscaled 3x)
and ``sheet_{camera}.png`` (all scenes and states) for a person to look at.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # mujoco.Renderer (segmentation) picks its GL at import

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from susie_bench.envs.calvin import fidelity as F  # noqa: E402
from susie_bench.envs.calvin import geometry as L  # noqa: E402
from susie_bench.envs.calvin import robot  # noqa: E402
from susie_bench.envs.calvin.env import CalvinEnv  # noqa: E402
from susie_bench.envs.calvin.scene import STATIC_CAMERA  # noqa: E402

SCENES = ("A", "B", "C", "D")
CAMERAS = {"static": STATIC_CAMERA, "gripper": robot.GRIPPER_CAMERA}
COLOUR_OF = {"red_block": "red", "blue_block": "blue", "pink_block": "pink"}
UPSCALE = {"static": 1, "gripper": 3}
TARGETS = {"centroid_px": 2.0, "iou": 0.7, "one_sim_only": 0, "pos_mm": 10.0, "orn_deg": 3.0, "width_mm": 5.0}


def load_rgb(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(path)
    return img[..., ::-1].copy()


def block_geoms(model: mujoco.MjModel) -> dict[str, list[int]]:
    """Colour -> geom ids of that block's body (every geom the block body carries)."""
    out = {}
    for name in L.BLOCK_NAMES:
        body = model.body(name).id
        out[COLOUR_OF[name]] = [int(i) for i in np.nonzero(model.geom_bodyid == body)[0]]
    return out


class Segmenter:
    """Exact block masks from MuJoCo's segmentation rendering with the env's cameras."""

    def __init__(self, env: CalvinEnv):
        self.model = env.model
        self.geoms = block_geoms(env.model)
        self.renderers = {}
        for cam, space in (("static", "rgb_static"), ("gripper", "rgb_gripper")):
            h, w = env.observation_space[space].shape[:2]
            r = mujoco.Renderer(env.model, h, w)
            r.enable_segmentation_rendering()
            self.renderers[cam] = r

    def masks(self, data: mujoco.MjData, cam: str) -> dict[str, np.ndarray]:
        r = self.renderers[cam]
        r.update_scene(data, camera=CAMERAS[cam])
        seg = r.render()
        ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        return F.masks_from_segmentation(ids, self.geoms)

    def close(self) -> None:
        for r in self.renderers.values():
            r.close()


def settle_motion_mm(env: CalvinEnv, obs: dict, steps: int) -> float | None:
    """Largest block displacement (mm) over ``steps`` steps that hold the robot where ``obs``
    (the reset's observation) has it."""
    if steps <= 0:
        return None
    start = obs["scene_obs"][6:].reshape(3, 6)[:, :3].copy()
    action = np.zeros(7)
    action[6] = obs["robot_obs"][14]
    moved = 0.0
    for _ in range(steps):
        step_obs, *_ = env.step(action)
        pos = step_obs["scene_obs"][6:].reshape(3, 6)[:, :3]
        moved = max(moved, float(np.linalg.norm(pos - start, axis=1).max()))
    return moved * 1e3


def run_states(ref: Path, states: dict, settle_steps: int, out: Path | None) -> dict:
    results = {}
    sheets = {cam: [] for cam in CAMERAS}
    for scene in SCENES:
        env = CalvinEnv(scene=scene)
        seg = Segmenter(env)
        scene_rows = {cam: [] for cam in CAMERAS}
        results[scene] = []
        for state in states["scenes"][scene]:
            k = state["k"]
            entry = {"k": k, "name": state.get("name", ""), "ok": True, "error": None, "cameras": {}}
            try:
                obs, _ = env.reset(options={"robot_obs": state["robot_obs"],
                                            "scene_obs": state["scene_obs_susie_order"]})
            except Exception as err:  # noqa: BLE001 - a rejected state is a result, not a crash
                entry.update(ok=False, error=f"{type(err).__name__}: {err}")
                obs = None
            for cam in CAMERAS:
                calvin = load_rgb(ref / "images" / f"{scene}_{k}_{cam}.png")
                ours = None if obs is None else obs[f"rgb_{cam}"]
                if ours is not None:
                    ref_masks = F.classify_block_colours(calvin)
                    our_masks = seg.masks(env.unwrapped.data, cam)
                    blocks = {c: F.compare_masks(ref_masks[c], our_masks[c], F.MIN_VISIBLE_PX[cam])
                              for c in F.BLOCK_COLOURS}
                    entry["cameras"][cam] = {"ssim": F.ssim(calvin, ours), "blocks": blocks}
                picture = F.side_by_side(calvin, ours, UPSCALE[cam], f"{scene}/{k}")
                scene_rows[cam].append(picture)
                if out is not None:
                    cv2.imwrite(str(out / f"{scene}_{k}_{cam}.png"), picture[..., ::-1])
            entry["settle_mm"] = settle_motion_mm(env, obs, settle_steps) if obs is not None else None
            results[scene].append(entry)
        for cam in CAMERAS:
            sheets[cam].append(scene_rows[cam])
        seg.close()
        env.close()
    if out is not None:
        for cam, rows in sheets.items():
            cv2.imwrite(str(out / f"sheet_{cam}.png"), F.contact_sheet(rows)[..., ::-1])
    return results


def run_actions(actions: dict) -> dict:
    start = actions["start"]
    env = CalvinEnv(scene=start["scene"], obs_mode="state")
    results = {}
    for name, seq in actions["sequences"].items():
        try:
            obs, _ = env.reset(options={"robot_obs": start["robot_obs"], "scene_obs": start["scene_obs_susie_order"]})
            devs = [F.robot_obs_deviation(obs["robot_obs"], seq["robot_obs"][0])]
            for t, action in enumerate(seq["actions"]):
                obs, *_ = env.step(np.asarray(action, dtype=np.float32))
                devs.append(F.robot_obs_deviation(obs["robot_obs"], seq["robot_obs"][t + 1]))
        except Exception as err:  # noqa: BLE001
            results[name] = {"ok": False, "error": f"{type(err).__name__}: {err}"}
            continue
        results[name] = {"ok": True, "steps": len(seq["actions"]), "per_step": devs}
        for key in ("pos_mm", "orn_deg", "width_mm"):
            worst = int(np.argmax([d[key] for d in devs]))
            results[name][f"{key}_max"] = devs[worst][key]
            results[name][f"{key}_max_step"] = worst
    env.close()
    return results


def summarise_images(results: dict) -> list[dict]:
    """One row per (scene, camera, block): mean / worst over the states both simulators show it."""
    rows = []
    for scene, entries in results.items():
        for cam in CAMERAS:
            done = [e["cameras"][cam] for e in entries if cam in e["cameras"]]
            for colour in F.BLOCK_COLOURS:
                b = [d["blocks"][colour] for d in done]
                c_mean, c_max = F.mean_and_worst([x["centroid_px"] for x in b], max)
                i_mean, i_min = F.mean_and_worst([x["iou"] for x in b], min)
                rows.append({
                    "scene": scene, "camera": cam, "block": colour,
                    "both_visible": sum(x["centroid_px"] is not None for x in b),
                    "calvin_only": sum(x["visible_calvin"] and not x["visible_ours"] for x in b),
                    "ours_only": sum(x["visible_ours"] and not x["visible_calvin"] for x in b),
                    "centroid_mean": c_mean, "centroid_max": c_max, "iou_mean": i_mean, "iou_min": i_min,
                })
    return rows


def fmt(v, spec=".2f") -> str:
    return "-" if v is None else format(v, spec)


def print_report(states: dict, img_rows: list[dict], acts: dict) -> dict:
    print("States (reset to each of CALVIN's states; settle = largest block motion in mm while the robot holds still)")
    print(f"{'scene':5s} {'resets ok':>9s}  {'settle mm per state':30s} failed resets")
    for scene, entries in states.items():
        settle = " ".join(f"{e['k']}:{fmt(e['settle_mm'], '.1f')}" for e in entries)
        failed = ", ".join(f"{e['k']} ({e['error']})" for e in entries if not e["ok"]) or "-"
        ok = sum(e["ok"] for e in entries)
        print(f"{scene:5s} {ok:>4d} / {len(entries):<2d}  {settle:30s} {failed}")
    print()
    print("Images (per scene and camera; mean / worst over the states)")
    print(f"{'scene':5s} {'camera':8s} {'SSIM mean':>9s} {'SSIM min':>8s} {'blocks in one sim only':>22s}")
    for scene, entries in states.items():
        for cam in CAMERAS:
            ssims = [e["cameras"][cam]["ssim"] for e in entries if cam in e["cameras"]]
            s_mean, s_min = F.mean_and_worst(ssims, min)
            one = sum(r["calvin_only"] + r["ours_only"] for r in img_rows if r["scene"] == scene and r["camera"] == cam)
            print(f"{scene:5s} {cam:8s} {fmt(s_mean, '.3f'):>9s} {fmt(s_min, '.3f'):>8s} {one:22d}")
    print()
    print("Blocks (centroid distance and IoU over the states where both simulators show the block;")
    print(f"visible = mask >= {F.MIN_VISIBLE_PX['static']} px static / {F.MIN_VISIBLE_PX['gripper']} px gripper)")
    print(f"{'scene':5s} {'camera':8s} {'block':5s} {'both':>4s} {'CALVIN only':>11s} {'ours only':>9s} "
          f"{'centroid px mean':>16s} {'max':>6s} {'IoU mean':>8s} {'min':>5s}")
    for r in img_rows:
        print(f"{r['scene']:5s} {r['camera']:8s} {r['block']:5s} {r['both_visible']:4d} {r['calvin_only']:11d} "
              f"{r['ours_only']:9d} {fmt(r['centroid_mean'], '.1f'):>16s} {fmt(r['centroid_max'], '.1f'):>6s} "
              f"{fmt(r['iou_mean']):>8s} {fmt(r['iou_min']):>5s}")
    print()
    print("Action sequences (scene D, from the pack's start state; largest deviation from CALVIN's robot_obs)")
    print(f"{'sequence':30s} {'steps':>5s} {'TCP mm':>7s} {'@step':>5s} {'orn deg':>7s} {'@step':>5s} "
          f"{'width mm':>8s} {'@step':>5s}")
    for name, r in acts.items():
        if not r["ok"]:
            print(f"{name:30s} failed: {r['error']}")
            continue
        print(f"{name:30s} {r['steps']:5d} {r['pos_mm_max']:7.1f} {r['pos_mm_max_step']:5d} "
              f"{r['orn_deg_max']:7.1f} {r['orn_deg_max_step']:5d} {r['width_mm_max']:8.1f} {r['width_mm_max_step']:5d}")
    print()

    all_blocks = [b for entries in states.values() for e in entries for cam in e["cameras"].values()
                  for b in cam["blocks"].values()]
    n_pairs = sum(b["centroid_px"] is not None for b in all_blocks)
    c_pass = sum(b["centroid_px"] is not None and b["centroid_px"] <= TARGETS["centroid_px"] for b in all_blocks)
    i_pass = sum(b["iou"] is not None and b["iou"] >= TARGETS["iou"] for b in all_blocks)
    one_only = sum(b["one_sim_only"] for b in all_blocks)
    failed = sum(not e["ok"] for entries in states.values() for e in entries)
    ok_acts = [r for r in acts.values() if r["ok"]]
    worst = {k: max((r[f"{k}_max"] for r in ok_acts), default=None) for k in ("pos_mm", "orn_deg", "width_mm")}
    checks = {
        "centroid": n_pairs > 0 and c_pass == n_pairs,
        "iou": n_pairs > 0 and i_pass == n_pairs,
        "one_sim_only": one_only == 0,
        "resets": failed == 0,
        "tcp_pos": len(ok_acts) == len(acts) and worst["pos_mm"] is not None and worst["pos_mm"] <= TARGETS["pos_mm"],
        "tcp_orn": len(ok_acts) == len(acts) and worst["orn_deg"] is not None and worst["orn_deg"] <= TARGETS["orn_deg"],
        "width": len(ok_acts) == len(acts) and worst["width_mm"] is not None and worst["width_mm"] <= TARGETS["width_mm"],
    }
    mark = {True: "ok", False: "FAIL"}
    print("Blocks per camera (over every state and block both simulators show):")
    for cam in CAMERAS:
        bs = [b for entries in states.values() for e in entries if cam in e["cameras"]
              for b in e["cameras"][cam]["blocks"].values()]
        n = sum(b["centroid_px"] is not None for b in bs)
        print(f"  {cam:8s} centroid <= {TARGETS['centroid_px']:g} px "
              f"{sum(b['centroid_px'] is not None and b['centroid_px'] <= TARGETS['centroid_px'] for b in bs)}/{n}, "
              f"IoU >= {TARGETS['iou']:g} {sum(b['iou'] is not None and b['iou'] >= TARGETS['iou'] for b in bs)}/{n}, "
              f"visible in one simulator only {sum(b['one_sim_only'] for b in bs)}")
    print(f"Summary: centroid <= {TARGETS['centroid_px']:g} px {c_pass}/{n_pairs} [{mark[checks['centroid']]}]; "
          f"IoU >= {TARGETS['iou']:g} {i_pass}/{n_pairs} [{mark[checks['iou']]}]; "
          f"visible in one simulator only {one_only} (target 0) [{mark[checks['one_sim_only']]}]; "
          f"failed resets {failed} [{mark[checks['resets']]}]; "
          f"TCP worst {fmt(worst['pos_mm'], '.1f')} mm (<= {TARGETS['pos_mm']:g}) [{mark[checks['tcp_pos']]}], "
          f"{fmt(worst['orn_deg'], '.1f')} deg (<= {TARGETS['orn_deg']:g}) [{mark[checks['tcp_orn']]}]; "
          f"width worst {fmt(worst['width_mm'], '.1f')} mm (<= {TARGETS['width_mm']:g}) [{mark[checks['width']]}]"
          f" -> {'ALL TARGETS MET' if all(checks.values()) else 'targets not met'}")
    return {"checks": checks, "centroid_pass": c_pass, "iou_pass": i_pass, "both_visible": n_pairs,
            "one_sim_only": one_only, "failed_resets": failed, "worst_actions": worst, "targets": TARGETS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reference", type=Path, required=True,
                        help="a CALVIN reference pack: states, renders and action traces measured from "
                             "calvin_env (github mees/calvin_env)")
    parser.add_argument("--out", type=Path, default=None, help="write results.json and comparison PNGs here")
    parser.add_argument("--settle-steps", type=int, default=30,
                        help="steps holding the robot still after each state's images (0: skip)")
    args = parser.parse_args()
    ref = args.reference
    states = json.loads((ref / "states.json").read_text())
    actions = json.loads((ref / "actions.json").read_text())
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    state_results = run_states(ref, states, args.settle_steps, args.out)
    action_results = run_actions(actions)
    img_rows = summarise_images(state_results)
    summary = print_report(state_results, img_rows, action_results)
    print(f"({time.perf_counter() - t0:.0f} s)")
    if args.out is not None:
        (args.out / "results.json").write_text(json.dumps({
            "reference": str(ref), "min_visible_px": F.MIN_VISIBLE_PX, "summary": summary,
            "image_summary": img_rows, "states": state_results, "actions": action_results,
        }, indent=1))
        print(f"wrote {args.out}/results.json and PNGs")


if __name__ == "__main__":
    main()
