"""Chains in worker processes: each worker builds its own agent and envs and streams records back.

Processes start with "spawn" (see :mod:`susie_bench.processes`). Chain ``i`` of
the to-do list goes to worker ``i % workers``; since a chain's record depends on its index and
the run seed only, the merged records are the same as with one worker.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import traceback
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from susie_bench.agents.registry import make_agent
from susie_bench.evaluation.chain_runner import ChainJob, ChainSettings, ChainStepper
from susie_bench.evaluation.errors import AgentBuildError, WorkerError
from susie_bench.processes import parent_gone, spawn_context, stream_messages, worker_processes


@dataclass(frozen=True)
class AgentRecipe:
    """How a worker gets its agent: by name and kwargs, or a (pickled) instance."""

    name: str | None = None
    kwargs: Mapping[str, Any] | None = None
    instance: Any = None

    def build(self) -> Any:
        if self.instance is not None:
            return self.instance
        try:
            return make_agent(self.name, **(self.kwargs or {}))
        except Exception as e:  # one message, whichever process builds it
            raise AgentBuildError(f"agent {self.name} could not be built: {e}") from e


def _worker_main(worker: int, recipe: AgentRecipe, settings: ChainSettings, jobs: Sequence[ChainJob], results: mp.Queue) -> None:
    # Ctrl-C reaches the whole process group; the parent handles it and terminates the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        stepper = ChainStepper(recipe.build(), settings)
        try:
            # A worker whose parent was killed stops at its next chain instead of running on.
            for record in stepper.run(jobs, should_stop=parent_gone):
                results.put(("chain", record))
        finally:
            stepper.close()
        results.put(("done", None))
    except BaseException:
        results.put(("crash", f"worker {worker}:\n{traceback.format_exc()}"))


def run_in_workers(recipe: AgentRecipe, settings: ChainSettings, jobs: Sequence[ChainJob], workers: int,
                   threads: int | None = None) -> Iterator[dict]:
    """Yield chain records from ``workers`` processes as they finish (in completion order);
    each worker gets ``threads`` threads (default: its share of the cores) and cores of its own."""
    results: mp.Queue = spawn_context().Queue()
    shards = [shard for shard in (list(jobs[w::workers]) for w in range(workers)) if shard]
    processes = worker_processes(_worker_main, [(w, recipe, settings, shard, results) for w, shard in enumerate(shards)],
                                 threads, "susie-bench-worker")
    try:
        for _, record in stream_messages(processes, results, WorkerError):  # only "chain" messages
            yield record
    finally:
        results.close()
        results.join_thread()
