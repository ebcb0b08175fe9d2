"""What serving costs: a served agent (``susie-bench serve``, a separate process on this machine,
reached over loopback) against the same agent in process, side by side in one run.

Two figures per agent:

* **ms per action**: one observation in, one action out, ``--calls`` times on a fixed
  observation (the codec, the websocket round trip and, for privileged agents, restoring the
  shadow env, on top of the agent's own time);
* **steps/s** of ``susie-bench run``'s chains (``--num-chains`` chains of ``--ep-len`` steps per
  instruction): in process with one worker, then served to one client (one worker) and to
  ``--clients`` clients (workers) at once.

Rounds interleave the modes so a slow spell of the machine hits them alike; the table gives
medians and the ratio to in-process.

    python benchmarks/remote_overhead.py                               # random, scripted, lcbc
    python benchmarks/remote_overhead.py --agents lcbc --num-chains 8 --repeats 3
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from susie_bench.agents import InstructionRefused, make_agent
from susie_bench.agents.base import agent_obs_mode
from susie_bench.agents.remote import RemoteAgent
from susie_bench.evaluation import evaluate
from susie_bench.envs import resolve_env_id


@contextlib.contextmanager
def served(agent: str, env: str):
    """``susie-bench serve`` in its own process (its own GIL, as a real server has); yields its URL."""
    process = subprocess.Popen([sys.executable, "-m", "susie_bench.cli", "serve", "--agent", agent, "--env", env,
                                "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = process.stdout.readline()
        if not line.startswith("serving"):
            raise SystemExit(f"the server for {agent} did not start")
        yield line.split(" at ")[1].split()[0]
    finally:
        process.terminate()
        process.wait(timeout=60)


def ms_per_action(agent, env_id: str, calls: int) -> float:
    """Median milliseconds of one act call (batch of one) on a fixed observation."""
    batched = callable(getattr(agent, "act_batch", None))
    slot = {"slot": 0} if batched else {}
    obs_mode = agent.metadata["obs_mode"] if isinstance(agent, RemoteAgent) else agent_obs_mode(agent)
    env = gym.make(env_id, obs_mode=obs_mode)
    obs, _ = env.reset(seed=0)
    agent.batch_size = 1
    if callable(getattr(agent, "attach", None)):
        agent.attach(env.unwrapped, **slot)
    for instruction in ("open drawer", "close drawer"):  # one of the two is feasible (the scripted expert asks)
        try:
            agent.reset(instruction, **slot)
            break
        except InstructionRefused:
            continue
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        agent.act_batch([obs], [0]) if batched else agent.act(obs)
        times.append(time.perf_counter() - start)
    env.close()
    return 1000 * statistics.median(times)


def steps_per_second(agent: str, kwargs: dict, env: str, chains: int, ep_len: int, workers: int, out: Path) -> float:
    start = time.perf_counter()
    result = evaluate(agent, env, chains, ep_len=ep_len, workers=workers, agent_kwargs=kwargs, out_dir=out,
                      progress=False)
    wall = time.perf_counter() - start
    return sum(s["steps"] for chain in result.chains for s in chain["subtasks"]) / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", nargs="+", default=["random", "scripted", "lcbc"])
    parser.add_argument("--env", default="calvin-D")
    parser.add_argument("--num-chains", type=int, default=4)
    parser.add_argument("--ep-len", type=int, default=60)
    parser.add_argument("--clients", type=int, default=2, help="workers sharing one server (default 2)")
    parser.add_argument("--calls", type=int, default=100, help="act calls for ms per action (default 100)")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    env_id = resolve_env_id(args.env)

    print(f"{args.env}, {args.num_chains} chains of ep_len {args.ep_len}, {os.cpu_count()} CPUs, "
          f"{args.repeats} round(s), server in its own process over loopback\n")
    print("| agent | ms/action in process | ms/action served | steps/s in process | steps/s served, 1 client "
          f"| steps/s served, {args.clients} clients | served / in process (1 client) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name in args.agents:
        figures: dict[str, list[float]] = {k: [] for k in ("ms_local", "ms_remote", "sps_local", "sps_1", "sps_k")}
        with served(name, args.env) as url, tempfile.TemporaryDirectory() as tmp:
            for round_no in range(args.repeats):
                figures["ms_local"].append(ms_per_action(make_agent(name), env_id, args.calls))
                remote = RemoteAgent(url)
                figures["ms_remote"].append(ms_per_action(remote, env_id, args.calls))
                remote.close()
                run = Path(tmp) / str(round_no)
                common = (args.env, args.num_chains, args.ep_len)
                figures["sps_local"].append(steps_per_second(name, {}, *common, 1, run / "local"))
                figures["sps_1"].append(steps_per_second("remote", {"url": url}, *common, 1, run / "remote1"))
                figures["sps_k"].append(steps_per_second("remote", {"url": url}, *common, args.clients,
                                                         run / "remotek"))
        m = {k: statistics.median(v) for k, v in figures.items()}
        ratio = statistics.median(np.array(figures["sps_1"]) / np.array(figures["sps_local"]))
        print(f"| {name} | {m['ms_local']:.2f} | {m['ms_remote']:.2f} | {m['sps_local']:.0f} | {m['sps_1']:.0f} "
              f"| {m['sps_k']:.0f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
