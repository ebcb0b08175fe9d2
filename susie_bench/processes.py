"""Worker processes that stream messages back to their parent (evaluation and data collection).

Workers start with "spawn": a forked copy of a process that has rendered inherits its OpenGL
context and hangs in Mesa (and forked MuJoCo or CUDA state is no better). A worker puts
``(kind, payload)`` tuples on the results queue, ending with ``("done", None)``, or
``("crash", traceback_text)`` if it raised.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue
import sys
from collections.abc import Iterator, Sequence
from typing import Any

POLL_SECONDS = 1.0
# The thread pools a worker's share of cores caps: OpenMP (torch's intra-op pool reads it at
# import), MKL and OpenBLAS (numpy), and Mesa's llvmpipe rasteriser (read when a GL context is made).
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "LP_NUM_THREADS")


def spawn_context():
    return mp.get_context("spawn")


def available_cores() -> list[int]:
    """The cores this process may run on."""
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))


def threads_per_worker(workers: int, threads: int | None = None) -> int:
    """``threads`` if given, else each of ``workers`` processes' share of the cores (at least 1)."""
    if threads is not None:
        if not isinstance(threads, int) or isinstance(threads, bool) or threads < 1:
            raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
        return threads
    return max(1, len(available_cores()) // workers)


def limit_threads(threads: int) -> None:
    """Cap this process's thread pools (torch's, OpenMP's, BLAS's, llvmpipe's) at ``threads``.
    An agent's own ``threads`` argument, applied when it is built, still overrides torch's."""
    for variable in THREAD_VARIABLES:
        os.environ[variable] = str(threads)
    if "torch" in sys.modules:  # already imported (its pool size read): set it directly
        sys.modules["torch"].set_num_threads(threads)


@contextlib.contextmanager
def limited_threads(threads: int) -> Iterator[None]:
    """:func:`limit_threads` for a while in this process, then as before: a caller's process
    (and the programs it starts later) keeps its own settings."""
    saved = {variable: os.environ.get(variable) for variable in THREAD_VARIABLES}
    torch = sys.modules.get("torch")
    saved_torch = torch.get_num_threads() if torch is not None else None
    limit_threads(threads)
    try:
        yield
    finally:
        for variable, value in saved.items():
            if value is None:
                os.environ.pop(variable, None)
            else:
                os.environ[variable] = value
        if saved_torch is not None:
            torch.set_num_threads(saved_torch)


def share_cores(worker: int, workers: int, threads: int) -> None:
    """In worker ``worker`` of ``workers``: cap its thread pools at ``threads`` and, when the
    workers' threads fit the cores, pin it to cores of its own. Without this, each of two
    workers' torch (and llvmpipe) starts a thread per core and they fight over them: 20 LCBC
    chains on 2 workers took longer than 50 with one thread each."""
    limit_threads(threads)
    cores = available_cores()
    if hasattr(os, "sched_setaffinity") and workers * threads <= len(cores):
        os.sched_setaffinity(0, cores[worker * threads:(worker + 1) * threads])


def _shared_cores_main(target: Any, worker: int, workers: int, threads: int, *args: Any) -> None:
    share_cores(worker, workers, threads)
    target(*args)


def worker_processes(target: Any, worker_args: Sequence[tuple], threads: int | None, name: str) -> list[Any]:
    """One spawned (not started) process per entry of ``worker_args``, running ``target(*args)``
    with its share of the cores (:func:`share_cores`; ``threads`` each, default cores / workers)."""
    ctx, workers = spawn_context(), len(worker_args)
    per_worker = threads_per_worker(workers, threads)
    return [ctx.Process(target=_shared_cores_main, args=(target, w, workers, per_worker, *args), daemon=True,
                        name=f"{name}-{w}") for w, args in enumerate(worker_args)]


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
    ``target(*args, job_queue, results)``, each with its share of the cores
    (:func:`worker_processes`). The job queue holds ``jobs`` and then one ``None`` per worker, so
    a worker takes one job at a time (:func:`queued_jobs`), which balances the load."""
    ctx = spawn_context()
    # Held here until the workers end: Process.start() drops its arguments, and a queue no one
    # holds is unlinked before a spawned child has unpickled it.
    job_queue, results = ctx.Queue(), ctx.Queue()
    for job in jobs:
        job_queue.put(job)
    processes = worker_processes(target, [(*args, job_queue, results)] * min(workers, len(jobs)), None, name)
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
