"""Worker processes get their share of the cores: thread pools capped, pinned when they fit."""

from __future__ import annotations

import os

import pytest

from susie_bench.processes import available_cores, spawn_context, threads_per_worker, worker_processes


def report_resources(results) -> None:
    import torch  # imported after the caps, as an agent's module would be

    results.put({"omp": os.environ["OMP_NUM_THREADS"], "llvmpipe": os.environ["LP_NUM_THREADS"],
                 "torch": torch.get_num_threads(), "cores": sorted(os.sched_getaffinity(0))})


def resources_of(workers: int, threads: int | None) -> list[dict]:
    results = spawn_context().Queue()
    processes = worker_processes(report_resources, [(results,)] * workers, threads, "test-worker")
    for process in processes:
        process.start()
    reports = [results.get(timeout=120) for _ in processes]
    for process in processes:
        process.join(timeout=60)
    return sorted(reports, key=lambda r: r["cores"])


def test_workers_share_the_cores_and_are_pinned_when_they_fit():
    cores = available_cores()
    reports = resources_of(len(cores), None)  # one worker per core: one thread each, a core each
    assert [r["cores"] for r in reports] == [[c] for c in cores]
    assert all(r["omp"] == r["llvmpipe"] == "1" and r["torch"] == 1 for r in reports)


def test_explicit_threads_win_and_oversubscribed_workers_are_not_pinned():
    cores = available_cores()
    reports = resources_of(2, len(cores))  # 2 x all cores: more threads than cores, so no pinning
    assert all(r["torch"] == len(cores) and r["cores"] == cores for r in reports)


def test_threads_per_worker():
    cores = len(available_cores())
    assert threads_per_worker(1) == cores and threads_per_worker(cores * 4) == 1 and threads_per_worker(3, 5) == 5
    with pytest.raises(ValueError, match="threads must be an integer >= 1"):
        threads_per_worker(2, 0)
