"""Connecting to Ray for scale-out (``--backend ray``), shared by evaluation and data collection.

Ray is an optional dependency (``pip install 'susie_bench[ray]'``); this module imports it only
when asked. ``address=None`` starts a private local instance bound to the loopback interface
(no dashboard, no usage reporting) and shuts it down afterwards; an address (``"auto"``,
``"ray://head:10001"``, ``"10.0.0.5:6379"``) joins a running cluster and leaves it running. If
Ray is already initialised in this process (a notebook, a test), that connection is used as is.
"""

from __future__ import annotations

import contextlib
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

# Ray retries a task whose worker process or node died (not one whose code raised) this many
# times; the chain records it returns depend on (seed, chain index) only, so a retry costs time,
# never different numbers.
DEFAULT_MAX_RETRIES = 3


class RayTaskFailed(Exception):
    """A task raised, or lost its worker more often than it may be retried."""

    def __init__(self, batch: Sequence[Any], error: Exception) -> None:
        super().__init__(f"a Ray task failed: {error}")
        self.batch, self.error = batch, error


class RayUnavailable(ImportError):
    """``--backend ray`` without Ray installed."""


def import_ray() -> Any:
    try:
        import ray
    except ImportError as e:
        raise RayUnavailable(
            "--backend ray needs Ray: pip install 'susie_bench[ray]' (or pip install ray)"
        ) from e
    return ray


@contextlib.contextmanager
def connected(address: str | None = None, **init_kwargs: Any) -> Iterator[Any]:
    """Yield the ``ray`` module, connected: to ``address``, or to a new loopback-only local
    instance (``init_kwargs`` go to ``ray.init``, e.g. ``num_cpus``). On the way out the
    driver disconnects (a local instance stops with it; a cluster runs on)."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    if address is None:
        with _loopback_only(ray):
            ray.init(include_dashboard=False, _node_ip_address="127.0.0.1", **init_kwargs)
    else:
        ray.init(address=address, **init_kwargs)
    try:
        yield ray
    finally:
        ray.shutdown()


@contextlib.contextmanager
def _loopback_only(ray: Any) -> Iterator[None]:
    """While a private local instance starts: no reporting to Ray's usage-stats service, and
    every server on 127.0.0.1. (On Linux Ray swaps a node address of 127.0.0.1 for the
    machine's outward address unless clustering is off, its OS X / Windows default; its
    servers then listen on all interfaces.)"""
    from ray._private import ray_constants

    saved_env = {name: os.environ.get(name) for name in _LOCAL_ENV}
    saved_cluster = ray_constants.ENABLE_RAY_CLUSTER
    for name, value in _LOCAL_ENV.items():
        os.environ.setdefault(name, value)  # inherited by the Ray processes started now
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = saved_cluster
        for name, value in saved_env.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


_LOCAL_ENV = {"RAY_USAGE_STATS_ENABLED": "0", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}


def run_batches(
    ray: Any, fn: Callable[..., list], shared: Sequence[Any], batches: Iterable[Sequence[Any]], *,
    max_in_flight: int | None = None, max_retries: int = DEFAULT_MAX_RETRIES, num_cpus: float = 1,
) -> Iterator[Any]:
    """``fn(*shared, batch)`` as one Ray task per batch; yields the items of each task's list as
    the task finishes (completion order).

    ``shared`` goes to the object store once; at most ``max_in_flight`` tasks are submitted at a
    time (``None``: all). A task whose worker process or node dies is re-run up to
    ``max_retries`` times; one whose code raises is not (it would raise again): either failure
    raises :class:`RayTaskFailed`. Leaving early (an error, an interrupt, ``close()``) cancels the
    tasks still in flight.
    """
    task = ray.remote(fn).options(max_retries=max_retries, retry_exceptions=False, num_cpus=num_cpus)
    shared_refs = [ray.put(obj) for obj in shared]
    todo = deque(batches)
    pending: dict[Any, Sequence[Any]] = {}
    try:
        while todo or pending:
            while todo and (max_in_flight is None or len(pending) < max_in_flight):
                batch = todo.popleft()
                pending[task.remote(*shared_refs, batch)] = batch
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                batch = pending.pop(ref)
                try:
                    results = ray.get(ref)
                except ray.exceptions.RayError as e:
                    raise RayTaskFailed(batch, e) from None
                yield from results
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
