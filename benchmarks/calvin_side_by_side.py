"""susie_bench's CALVIN scene D beside CALVIN itself (calvin_env on PyBullet), measured in one run.

    python benchmarks/calvin_side_by_side.py --calvin-python PY --calvin-root DIR
        [--steps 300] [--repeats 5] [--core 0] [--ranges 1,0.5] [--modes state,rgb] [--json OUT]

Four cases: random relative actions uniform in [-1, 1] and in [-0.5, 0.5] (the gripper command
the sign of a uniform draw, as CALVIN takes only +-1), each with both cameras (CALVIN's 200 x
200 static and 84 x 84 gripper views) and state only (nothing rendered). The same seeded
actions go to both simulators. Each simulator and observation mode runs in a worker process
of its own, made once and kept, every worker pinned to the same core (``--core``), and the
workers take turns: each round runs every case once in each simulator (which simulator goes
first alternates between rounds), each run being a reset and then ``--steps`` timed steps. So
the two simulators meet the same machine, minute by minute; the ratio is taken per round and
its median, minimum and maximum over the ``--repeats`` rounds are printed, with each side's
median steps/s per second of wall time and per second of its own CPU time (on a machine busy
with other work the CPU-time rate stays closer to what an idle core gives).

What is timed is one ``env.step`` per action, including the observation (and, for susie_bench,
the info dict) it returns. susie_bench: ``gym.make("susie_bench/CalvinD-v0", obs_mode=...)``,
each run from ``reset(seed=0)``; images through Mesa's software rasteriser (EGL), held to one
thread (``LP_NUM_THREADS=1``) like the rest of the worker. CALVIN: calvin_env's
``PlayTableSimEnv`` built from its own Hydra configuration (``conf/config_data_collection.yaml``
with ``scene=calvin_scene_D``, ``cameras=static_and_gripper`` or ``no_cameras``, no VR, no GUI,
no EGL plugin, so the cameras render with PyBullet's TinyRenderer, as CALVIN's dataset was
rendered; ``use_scene_info=True`` as in CALVIN's evaluation, so that its step returns what task
checks need, as ours does: scene info costs CALVIN ~10% of a state-only step), each run from
``env.reset()`` (CALVIN's robot at neutral, the scene's configured start).

The script installs nothing. ``--calvin-python`` is a Python interpreter that can import
calvin_env; ``--calvin-root`` is a checkout of calvin_env (its ``conf/`` and ``data/`` are read
from there). One way to make both (calvin_env's ``tacto`` submodule is only needed for tactile
sensors, which these cameras do not use, so it may stay empty)::

    git clone https://github.com/mees/calvin_env.git CALVIN_ROOT   # commit 797142c measured
    python -m venv CALVIN_VENV
    CALVIN_VENV/bin/pip install "numpy<2" pybullet==3.2.7 gym==0.26.2 hydra-core hydra-colorlog \\
        omegaconf scipy opencv-python-headless gitpython numpy-quaternion tqdm
    CALVIN_VENV/bin/pip install --no-deps -e CALVIN_ROOT
    python benchmarks/calvin_side_by_side.py --calvin-python CALVIN_VENV/bin/python --calvin-root CALVIN_ROOT

(pybullet ships wheels for common Pythons; where it has none, pip compiles it, which takes
10-15 minutes.) The worker half of this file runs under ``--calvin-python`` and needs only
numpy, Hydra and calvin_env there.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from datetime import datetime, timezone

import numpy as np

SEED = 0
WARMUP_STEPS = 20
MODES = ("rgb", "state")
MODE_LABEL = {"rgb": "both cameras", "state": "state only"}


def make_actions(steps: int, bound: float, seed: int = SEED) -> np.ndarray:
    """``steps`` relative actions: dims 0-5 uniform in [-bound, bound], the gripper +-1."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-bound, bound, (steps, 7))
    a[:, 6] = np.where(rng.uniform(-1, 1, steps) > 0, 1.0, -1.0)
    return a


# -- workers (one process per simulator and observation mode) -------------------------------------
def _ours(mode: str):
    import gymnasium as gym
    import mujoco

    import susie_bench  # noqa: F401  (registers the envs)

    env = gym.make("susie_bench/CalvinD-v0", obs_mode=mode, max_episode_steps=None)
    return (lambda: env.reset(seed=SEED)), env.step, {"mujoco": mujoco.__version__}


def _calvin(mode: str, root: str):
    import hydra
    from hydra import compose, initialize_config_dir

    cameras = "static_and_gripper" if mode == "rgb" else "no_cameras"
    with initialize_config_dir(config_dir=os.path.join(root, "conf"), version_base=None):
        cfg = compose("config_data_collection", overrides=[
            f"cameras={cameras}", "scene=calvin_scene_D", "use_vr=false", f"data_path={os.path.join(root, 'data')}",
        ])
    # use_scene_info as CALVIN's evaluation has it (calvin_env's get_env): each step's info then
    # holds what its task checks need (contacts, object poses, joints, lights), as ours does.
    env = hydra.utils.instantiate(cfg.env, show_gui=False, use_vr=False, use_scene_info=True, use_egl=False)
    from importlib.metadata import version

    import pybullet

    versions = {"pybullet": version("pybullet"), "pybullet_api": pybullet.getAPIVersion()}
    return env.reset, env.step, versions


def worker(sim: str, mode: str, core: int, calvin_root: str | None) -> None:
    """Serve timing requests on stdin (one JSON object a line), answering on stdout; anything
    the simulators print goes to stderr."""
    os.sched_setaffinity(0, {core})
    proto = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # C-level prints (PyBullet's) must not reach the protocol pipe
    sys.stdout = sys.stderr
    reset, step, versions = _ours(mode) if sim == "ours" else _calvin(mode, calvin_root)
    reset()
    for a in make_actions(WARMUP_STEPS, 1.0, seed=SEED + 1):  # first render makes the GL context
        step(a)
    proto.write(json.dumps({"ready": True, "versions": versions, "python": platform.python_version()}) + "\n")
    for line in sys.stdin:
        cmd = json.loads(line)
        actions = make_actions(cmd["steps"], cmd["bound"])
        reset()
        wall, cpu = time.perf_counter(), time.process_time()
        for a in actions:
            step(a)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        proto.write(json.dumps({"wall": wall, "cpu": cpu}) + "\n")


class Worker:
    def __init__(self, python: str, sim: str, mode: str, core: int, calvin_root: str | None, log):
        env = dict(os.environ, LP_NUM_THREADS="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                   MKL_NUM_THREADS="1")
        cmd = [python, os.path.abspath(__file__), "--worker", sim, "--mode", mode, "--core", str(core)]
        if calvin_root:
            cmd += ["--calvin-root", calvin_root]
        self.name = f"{sim}/{mode}"
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
                                     text=True, env=env, cwd=os.path.dirname(os.path.abspath(__file__)))
        self.hello = self._read()

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"worker {self.name} exited (status {self.proc.wait()}); see its log")
        return json.loads(line)

    def run(self, steps: int, bound: float) -> dict:
        self.proc.stdin.write(json.dumps({"steps": steps, "bound": bound}) + "\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self) -> None:
        if self.proc.stdin:
            self.proc.stdin.close()
        self.proc.wait(timeout=60)


def machine() -> dict:
    cpu = "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "nproc": os.cpu_count(),
            "cpu": cpu, "kernel": platform.release()}


def calvin_commit(root: str) -> str:
    try:
        return subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calvin-python", help="a Python that can import calvin_env (see above)")
    parser.add_argument("--calvin-root", help="the calvin_env checkout (its conf/ and data/)")
    parser.add_argument("--steps", type=int, default=300, help="timed steps per run")
    parser.add_argument("--repeats", type=int, default=5, help="rounds (each runs every case in both simulators)")
    parser.add_argument("--core", type=int, default=min(os.sched_getaffinity(0)), help="the core every worker runs on")
    parser.add_argument("--ranges", default="1,0.5", help="action bounds b, actions uniform in [-b, b]")
    parser.add_argument("--modes", default="rgb,state", help="rgb (both cameras) and/or state")
    parser.add_argument("--json", help="write every measurement here")
    parser.add_argument("--log", default=os.devnull, help="the workers' stderr (simulator chatter)")
    parser.add_argument("--worker", choices=("ours", "calvin"), help=argparse.SUPPRESS)
    parser.add_argument("--mode", choices=MODES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(args.worker, args.mode, args.core, args.calvin_root)
    if not args.calvin_python or not args.calvin_root:
        parser.error("--calvin-python and --calvin-root are required (see the module docstring for how to make them)")
    if not os.path.isdir(os.path.join(args.calvin_root, "conf", "scene")):
        parser.error(f"--calvin-root {args.calvin_root} has no conf/scene/: not a calvin_env checkout")
    bounds = [float(b) for b in args.ranges.split(",")]
    modes = [m for m in args.modes.split(",") if m]

    log = open(args.log, "a")
    workers = {}
    try:
        for mode in modes:
            workers[("ours", mode)] = Worker(sys.executable, "ours", mode, args.core, None, log)
            workers[("calvin", mode)] = Worker(args.calvin_python, "calvin", mode, args.core, args.calvin_root, log)
        runs = {(sim, mode, b): [] for sim in ("ours", "calvin") for mode in modes for b in bounds}
        for r in range(args.repeats):
            order = ("ours", "calvin") if r % 2 == 0 else ("calvin", "ours")
            for mode in modes:
                for b in bounds:
                    for sim in order:
                        runs[(sim, mode, b)].append(workers[(sim, mode)].run(args.steps, b))
            print(f"round {r + 1}/{args.repeats} done", file=sys.stderr, flush=True)
    finally:
        for w in workers.values():
            try:
                w.close()
            except Exception:  # noqa: BLE001
                w.proc.kill()
        log.close()

    info = machine()
    info.update(calvin_env=calvin_commit(args.calvin_root), core=args.core, steps=args.steps, repeats=args.repeats,
                ours=workers[("ours", modes[0])].hello, calvin=workers[("calvin", modes[0])].hello)
    print(f"{info['date']}; {info['nproc']} cores, {info['cpu']}; every worker on core {args.core}")
    print(f"susie_bench: MuJoCo {info['ours']['versions'].get('mujoco', '?')}, Python {info['ours']['python']}; "
          f"CALVIN: calvin_env {info['calvin_env']}, PyBullet {info['calvin']['versions'].get('pybullet', '?')} "
          f"(API {info['calvin']['versions'].get('pybullet_api', '?')}), TinyRenderer, Python {info['calvin']['python']}")
    print(f"scene D, {args.steps} steps per run, {args.repeats} rounds, seeded uniform random relative actions")
    print(f"{'actions':12s} {'observations':13s} {'ours steps/s':>12s} {'CALVIN steps/s':>14s} "
          f"{'ratio (median, min-max)':>24s} {'CPU-time ratio':>15s}")
    rows = []
    for b in bounds:
        for mode in modes:
            ours, calvin = runs[("ours", mode, b)], runs[("calvin", mode, b)]
            o_rate = np.array([args.steps / x["wall"] for x in ours])
            c_rate = np.array([args.steps / x["wall"] for x in calvin])
            ratio = o_rate / c_rate
            cpu_ratio = np.array([c["cpu"] / o["cpu"] for o, c in zip(ours, calvin)])
            rows.append({"bound": b, "mode": mode, "ours_steps_per_s": o_rate.tolist(),
                         "calvin_steps_per_s": c_rate.tolist(), "ratio": ratio.tolist(), "cpu_ratio": cpu_ratio.tolist(),
                         "ours": ours, "calvin": calvin})
            print(f"[-{b:g}, {b:g}]{'':{max(0, 12 - len(f'[-{b:g}, {b:g}]'))}s} {MODE_LABEL[mode]:13s} "
                  f"{np.median(o_rate):12.1f} {np.median(c_rate):14.1f} "
                  f"{np.median(ratio):10.1f}x ({ratio.min():.1f}-{ratio.max():.1f}) {np.median(cpu_ratio):14.1f}x")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"machine": info, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
