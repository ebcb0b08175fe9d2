"""Worker processes that stream messages back to their parent (evaluation and data collection).

Workers start with "spawn": a forked copy of a process that has rendered inherits its OpenGL
context and hangs in Mesa (and forked MuJoCo or CUDA state is no better). A worker puts
``(kind, payload)`` tuples on the results queue, ending with ``("done", None)``, or
``("crash", traceback_text)`` if it raised.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
from collections.abc import Iterator, Sequence
from typing import Any

POLL_SECONDS = 1.0


def spawn_context():
    return mp.get_context("spawn")


def parent_gone() -> bool:
    """In a worker: whether the parent died (so the worker stops instead of running on)."""
    parent = mp.parent_process()
    return parent is not None and not parent.is_alive()


def queued_jobs(jobs: Any) -> Iterator[Any]:
    """In a worker: the jobs on the parent's queue up to a ``None``, or until the parent dies."""
    while not parent_gone():
        job = jobs.get()
        if job is None:
            return
        yield job


def stream_job_messages(target: Any, args: tuple, jobs: Sequence[Any], workers: int, name: str,
                        error: type[Exception]) -> Iterator[tuple[str, Any]]:
    """:func:`stream_messages` of ``min(workers, len(jobs))`` spawned processes running
    ``target(*args, job_queue, results)``. The job queue holds ``jobs`` and then one ``None`` per
    worker, so a worker takes one job at a time (:func:`queued_jobs`), which balances the load."""
    ctx = spawn_context()
    # Held here until the workers end: Process.start() drops its arguments, and a queue no one
    # holds is unlinked before a spawned child has unpickled it.
    job_queue, results = ctx.Queue(), ctx.Queue()
    for job in jobs:
        job_queue.put(job)
    processes = [ctx.Process(target=target, args=(*args, job_queue, results), daemon=True, name=f"{name}-{w}")
                 for w in range(min(workers, len(jobs)))]
    for _ in processes:
        job_queue.put(None)
    yield from stream_messages(processes, results, error)


def stream_messages(processes: Sequence[Any], results: Any, error: type[Exception]) -> Iterator[tuple[str, Any]]:
    """Start ``processes`` and yield their messages until each has sent ``"done"``.

    A ``"crash"`` message or a worker that dies raises ``error``; on the way out (finished,
    raised or abandoned) every worker still alive is terminated and all are joined.
    """
    for process in processes:
        process.start()
    try:
        running = len(processes)
        while running:
            try:
                kind, payload = results.get(timeout=POLL_SECONDS)
            except queue.Empty:
                dead = [p for p in processes if p.exitcode not in (None, 0)]
                if dead:
                    raise error(f"worker process {dead[0].name} died with exit code {dead[0].exitcode}") from None
                continue
            if kind == "done":
                running -= 1
            elif kind == "crash":
                raise error(f"a worker process failed:\n{payload}")
            else:
                yield kind, payload
    finally:
        for process in processes:
            if process.is_alive():
                process.terminate()
        for process in processes:
            process.join(timeout=10)
