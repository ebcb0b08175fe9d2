"""Does a policy agent stall? How still the arm stays in the instructions it fails, with the
policy sampled deterministically (zero noise, the evaluation default) and with sampled noise.

    python benchmarks/policy_motion.py                                   # lcbc, 50 chains on calvin-D
    python benchmarks/policy_motion.py --agent moo --num-chains 20
    python benchmarks/policy_motion.py --agent-kwarg checkpoint=runs/lcbc/checkpoints/0020000/model

Both modes run the same chains (CALVIN's sampling, seed 0) in this process, one after the
other; a recording wrapper keeps every step's TCP position. For the instructions that run out
of steps (failed ones) it prints the share of steps in which the TCP moved less than 1 mm, the
longest such stretch, and the share of failures whose last 60 steps cover less than 2 cm of
path: an arm that has come to rest. A deterministic policy gives the same action chunk for the
same image, so once the image stops changing the action does too; noise can move it on.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import numpy as np

from susie_bench.agents.registry import make_agent
from susie_bench.evaluation import evaluate

STILL_M = 0.001  # a step in which the TCP moves less than this is "still"
REST_STEPS, REST_PATH_M = 60, 0.02  # a failure ends at rest: its last 60 steps cover < 2 cm


class MotionRecorder:
    """Wraps a batching agent and keeps, per instruction, the TCP position of every step."""

    def __init__(self, agent):
        self.agent = agent
        self.obs_mode = agent.obs_mode
        self.segments: list[list[np.ndarray]] = []
        self._current: dict[int, list[np.ndarray]] = {}

    @property
    def batch_size(self) -> int:
        return self.agent.batch_size

    @batch_size.setter
    def batch_size(self, size: int) -> None:  # the harness sets the run's lockstep size: the agent pads to it
        self.agent.batch_size = size

    def seed(self, seed: int, slot: int = 0) -> None:
        self.agent.seed(seed, slot=slot)

    def reset(self, instruction: str, slot: int = 0) -> None:
        self.agent.reset(instruction, slot=slot)
        self._current[slot] = []
        self.segments.append(self._current[slot])

    def act_batch(self, observations: Sequence[dict], slots: Sequence[int]) -> np.ndarray:
        for obs, slot in zip(observations, slots):
            self._current[slot].append(np.asarray(obs["robot_obs"][:3], dtype=np.float64))
        return self.agent.act_batch(observations, slots)


def longest_run(mask: np.ndarray) -> int:
    best = run = 0
    for still in mask:
        run = run + 1 if still else 0
        best = max(best, run)
    return best


def motion_summary(segments: list[list[np.ndarray]], ep_len: int) -> dict[str, float]:
    failed = [np.stack(s) for s in segments if len(s) >= ep_len]
    steps = [np.linalg.norm(np.diff(s, axis=0), axis=1) for s in failed]
    still = [d < STILL_M for d in steps]
    return {
        "instructions": len(segments),
        "failed": len(failed),
        "still_share": float(np.mean([m.mean() for m in still])) if failed else float("nan"),
        "longest_still_median": float(np.median([longest_run(m) for m in still])) if failed else float("nan"),
        "at_rest_share": float(np.mean([d[-REST_STEPS:].sum() < REST_PATH_M for d in steps])) if failed else float("nan"),
        "path_per_step_mm": float(np.mean([d.mean() for d in steps]) * 1000) if failed else float("nan"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agent", default="lcbc")
    parser.add_argument("--agent-kwarg", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--env", default="calvin-D")
    parser.add_argument("--num-chains", type=int, default=50)
    parser.add_argument("--ep-len", type=int, default=360)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args()
    kwargs = {}
    for pair in args.agent_kwarg:
        key, _, value = pair.partition("=")
        try:
            kwargs[key] = json.loads(value)
        except json.JSONDecodeError:
            kwargs[key] = value

    rows: dict[str, dict] = {}
    for deterministic in (True, False):
        recorder = MotionRecorder(make_agent(args.agent, **{**kwargs, "deterministic": deterministic}))
        result = evaluate(recorder, args.env, args.num_chains, ep_len=args.ep_len, progress=not args.no_progress)
        mode = "deterministic" if deterministic else "sampled"
        rows[mode] = {"first": result.chain_sr["1"], "avg_len": result.avg_seq_len,
                      **motion_summary(recorder.segments, args.ep_len)}

    print(f"{args.agent} on {args.env}, {args.num_chains} chains, {args.ep_len} steps per instruction; "
          f"failed instructions only: still = TCP moved < {STILL_M * 1000:g} mm in a step, at rest = "
          f"last {REST_STEPS} steps cover < {REST_PATH_M * 100:g} cm")
    print(f"{'mode':<14}{'1/5':>6}{'avg len':>9}{'failed':>8}{'still steps':>13}{'longest still':>15}"
          f"{'at rest':>9}{'mm/step':>9}")
    for mode, r in rows.items():
        print(f"{mode:<14}{r['first']:>6.2f}{r['avg_len']:>9.2f}{r['failed']:>8d}{r['still_share']:>13.2f}"
              f"{r['longest_still_median']:>15.0f}{r['at_rest_share']:>9.2f}{r['path_per_step_mm']:>9.1f}")


if __name__ == "__main__":
    main()
