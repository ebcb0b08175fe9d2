"""Where chains run: in this machine's processes (``"local"``, the default) or on a Ray cluster.

A backend turns the to-do list of :class:`ChainJob` into chain records, yielded as they finish
(in any order). Every backend evaluates a chain with the same code, :class:`ChainStepper`, and a
chain's record depends on (run seed, chain index) only, so the records, and the run directory
the harness writes from them, are the same whichever backend ran them and however the chains
were grouped. The harness alone writes the run directory, so ``--resume`` works across backends.

Ray (``RayBackend``): each Ray task builds the agent and envs and runs a small batch of chains
(``chains_per_task``, by default the lockstep batch size, so a batching agent fills its
batch). A task whose worker process or node dies is re-run by Ray up to ``max_retries`` times,
costing only its chains' time; a task whose code raises is not retried (it would raise again)
and fails the run with :class:`WorkerError`, like a crashed local worker. Chain videos are
written by the worker to ``video_dir``, which needs a filesystem shared with the driver when
the cluster has other machines.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol

from susie_bench.evaluation.chain_runner import ChainJob, ChainSettings, ChainStepper
from susie_bench.evaluation.errors import WorkerError
from susie_bench.evaluation.workers import AgentRecipe, run_in_workers
from susie_bench.processes import limit_threads, limited_threads, threads_per_worker
from susie_bench.ray_cluster import DEFAULT_MAX_RETRIES, RayTaskFailed, connected, import_ray, run_batches

BACKENDS = ("local", "ray")


class ChainBackend(Protocol):
    name: str
    sends_agent: bool  # whether the agent is pickled to other processes

    def chains(self, recipe: AgentRecipe, settings: ChainSettings, jobs: Sequence[ChainJob]) -> Iterator[dict]:
        """Yield the record of each job's chain as it finishes."""
        ...


def run_chains_here(recipe: AgentRecipe, settings: ChainSettings, jobs: Sequence[ChainJob]) -> Iterator[dict]:
    """The chains in this process, one agent for all of them."""
    stepper = ChainStepper(recipe.build(), settings)
    try:
        yield from stepper.run(jobs)
    finally:
        stepper.close()


@dataclass(frozen=True)
class LocalBackend:
    """``workers`` spawned processes (1: this process)."""

    workers: int = 1
    threads: int | None = None  # per worker; None: its share of the cores
    name: str = "local"

    @property
    def sends_agent(self) -> bool:
        return self.workers > 1

    @property
    def threads_per_worker(self) -> int:
        """What each worker's thread pools are capped at (one worker: this process's)."""
        return threads_per_worker(self.workers, self.threads)

    def chains(self, recipe: AgentRecipe, settings: ChainSettings, jobs: Sequence[ChainJob]) -> Iterator[dict]:
        if not jobs:
            return iter(())
        if self.workers == 1:
            return self._chains_here(recipe, settings, jobs)
        return run_in_workers(recipe, settings, jobs, self.workers, self.threads)

    def _chains_here(self, recipe: AgentRecipe, settings: ChainSettings, jobs: Sequence[ChainJob]) -> Iterator[dict]:
        with limited_threads(self.threads_per_worker):  # this process's own settings come back after
            yield from run_chains_here(recipe, settings, jobs)


def _ray_task(recipe: AgentRecipe, settings: ChainSettings, threads: int, jobs: Sequence[ChainJob]) -> list[dict]:
    """One Ray task: these chains, with an agent and envs of its own, on its CPUs' threads."""
    limit_threads(threads)
    return list(run_chains_here(recipe, settings, jobs))


@dataclass(frozen=True)
class RayBackend:
    """Chains as Ray tasks on the cluster at ``address`` (``None``: a local loopback instance;
    see :mod:`susie_bench.ray_cluster`).

    ``max_in_flight`` caps the tasks submitted at once (``None``: all; the cluster's CPUs then
    decide how many run), ``num_cpus`` is what each task asks the scheduler for.
    """

    address: str | None = None
    max_in_flight: int | None = None
    chains_per_task: int | None = None
    max_retries: int = DEFAULT_MAX_RETRIES
    num_cpus: float = 1
    name: str = "ray"
    sends_agent: bool = True

    @property
    def threads_per_worker(self) -> int:
        """Each task's thread pools: its CPUs (as Ray's own OMP_NUM_THREADS rule has it)."""
        return max(1, int(self.num_cpus))

    def __post_init__(self) -> None:
        for field_name in ("max_in_flight", "chains_per_task"):
            value = getattr(self, field_name)
            if value is not None and (not isinstance(value, int) or value < 1):
                raise ValueError(f"{field_name} must be an integer >= 1 or None, got {value!r}")
        if not isinstance(self.max_retries, int) or self.max_retries < 0:
            raise ValueError(f"max_retries must be an integer >= 0, got {self.max_retries!r}")
        import_ray()  # fail now, as a settings error, not when the first chain is due

    def chains(self, recipe: AgentRecipe, settings: ChainSettings, jobs: Sequence[ChainJob]) -> Iterator[dict]:
        if not jobs:
            return
        size = self.chains_per_task or settings.batch_size
        batches = [list(jobs[i:i + size]) for i in range(0, len(jobs), size)]
        with connected(self.address) as ray:
            try:
                yield from run_batches(ray, _ray_task, (recipe, settings, self.threads_per_worker), batches,
                                       max_in_flight=self.max_in_flight, max_retries=self.max_retries,
                                       num_cpus=self.num_cpus)
            except RayTaskFailed as e:
                chains = ", ".join(str(job.index) for job in e.batch)
                raise WorkerError(f"the Ray task for chains {chains} failed:\n{e.error}") from None


def make_backend(backend: str | ChainBackend, workers: int | None = None, address: str | None = None,
                 threads: int | None = None) -> ChainBackend:
    """A backend by name (``workers``: local processes, or Ray tasks in flight at once;
    ``threads``: each local worker's thread pools, default its share of the cores)."""
    if not isinstance(backend, str):
        if workers is not None or address is not None or threads is not None:
            raise ValueError("workers, address and threads go with a backend given by name, not a backend object")
        return backend
    if backend == "local":
        if address is not None:
            raise ValueError("address is for the ray backend")
        workers = workers if workers is not None else 1
        threads_per_worker(workers, threads)  # a bad value is refused now
        return LocalBackend(workers, threads)
    if backend == "ray":
        if threads is not None:
            raise ValueError("threads is for the local backend: Ray caps each task's threads at its num_cpus")
        return RayBackend(address=address, max_in_flight=workers)
    raise ValueError(f"unknown backend {backend!r}: one of {', '.join(BACKENDS)}")
