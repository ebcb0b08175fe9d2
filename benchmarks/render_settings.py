"""Milliseconds per frame of the CALVIN scene's two cameras under MuJoCo's default render
settings and under the ones susie_bench ships (see ``scene.build_spec``), side by side.

    python benchmarks/render_settings.py [--frames 100]

On a software rasteriser (Mesa llvmpipe through EGL, the headless default) the 4096 px shadow
map and 4x offscreen multisampling dominate the frame time; coarse tessellation of round
primitives halves what is left. Of the rest, the floor's rendering grid (a plane's third size:
0.1 m drew 10,000 quads, one per 0.5 m checker square gives the same pixels) and drawing the
floor after everything else (so that the parts of it the desk and robot hide are never shaded;
``MultiCameraRenderer(draw_last_group=...)``) save another 20-25 %, with identical images.
"""

from __future__ import annotations

import argparse
import time

import mujoco

from susie_bench.envs.calvin.furniture import FLOOR_GROUP
from susie_bench.envs.calvin.geometry import SCENES
from susie_bench.envs.calvin.scene import STATIC_CAMERA, build_spec
from susie_bench.envs.calvin.robot import GRIPPER_CAMERA
from susie_bench.envs.rendering import MultiCameraRenderer

VIEWS = {"static": (STATIC_CAMERA, 200, 200), "gripper": (GRIPPER_CAMERA, 84, 84)}


def fine_floor_grid(spec: mujoco.MjSpec) -> None:
    spec.geom("floor").size = [5, 5, 0.1]  # the rendering grid before issue 33


def mujoco_defaults(spec: mujoco.MjSpec) -> None:
    q = spec.visual.quality
    q.shadowsize, q.offsamples, q.numslices, q.numstacks, q.numquads = 4096, 4, 28, 16, 4
    for light in spec.lights:
        light.castshadow = True
    fine_floor_grid(spec)


def no_shadows_only(spec: mujoco.MjSpec) -> None:
    mujoco_defaults(spec)
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0
    for light in spec.lights:
        light.castshadow = False


def frame_ms(configure, frames: int, draw_last_group: int | None = None) -> dict[str, float]:
    spec = build_spec(SCENES["D"])
    configure(spec)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = MultiCameraRenderer(model, VIEWS, draw_last_group=draw_last_group)
    out = {}
    for view in VIEWS:
        renderer.render(data, (view,))
        start = time.perf_counter()
        for _ in range(frames):
            renderer.render(data, (view,))
        out[view] = (time.perf_counter() - start) / frames * 1e3
    renderer.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=100)
    args = parser.parse_args()
    rows = {
        "MuJoCo defaults (shadows 4096, 4x MSAA, fine tessellation)": frame_ms(mujoco_defaults, args.frames),
        "no shadows, no MSAA, fine tessellation": frame_ms(no_shadows_only, args.frames),
        "no shadows, no MSAA, coarse tessellation, floor grid 0.1 m": frame_ms(fine_floor_grid, args.frames),
        "... floor grid 0.5 m": frame_ms(lambda spec: None, args.frames),
        "susie_bench (... and the floor drawn last)": frame_ms(lambda spec: None, args.frames, FLOOR_GROUP),
    }
    base = sum(rows["MuJoCo defaults (shadows 4096, 4x MSAA, fine tessellation)"].values())
    print(f"{'settings':60s} {'static ms':>10s} {'gripper ms':>11s} {'speed-up':>9s}")
    for name, ms in rows.items():
        print(f"{name:60s} {ms['static']:10.2f} {ms['gripper']:11.2f} {base / sum(ms.values()):8.1f}x")


if __name__ == "__main__":
    main()
