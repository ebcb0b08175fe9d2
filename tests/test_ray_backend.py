"""``--backend ray``: chains as Ray tasks give the local backend's records byte for byte, resume
after an interrupted run, and a worker lost mid-run costs only its chains' re-run; collected
play data has the local backend's bytes.

One private Ray instance (2 CPUs, loopback only, started by :func:`susie_bench.ray_cluster.connected`,
this directory on its workers' PYTHONPATH for the fake expert) serves the whole module and is
shut down at its end; starting it takes most of the module's time (about 10 s on two cores).
Skipped without Ray (``pip install 'susie_bench[ray]'``). The default suite runs the
byte-for-byte (chained and single-task) and resume tests (~25 s with the start-up); the lost worker and collection are
``-m slow`` (~15 s more).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from susie_bench.agents.random_agent import RandomAgent
from susie_bench.cli import main
from susie_bench.evaluation import RunConfigError, WorkerError, evaluate, evaluate_single_task
from susie_bench.evaluation.backends import RayBackend
from susie_bench.evaluation.rundir import CHAINS_FILE, RESULTS_FILE, RunDirectory

ENV, NUM_CHAINS, EP_LEN = "calvin-D", 5, 40
# What legitimately differs between two runs of the same chains: timing and how they were run.
RUN_ONLY_KEYS = ("started_at", "updated_at", "elapsed_s", "workers", "backend", "batch_size", "command",
                 "resume_commands", "threads_per_worker")


def comparable(out: Path) -> dict:
    results = json.loads((out / RESULTS_FILE).read_text())
    return {k: v for k, v in results.items() if k not in RUN_ONLY_KEYS}


def run_args(out: Path, *extra: str, agent: str = "scripted") -> list[str]:
    return ["run", "--agent", agent, "--env", ENV, "--num-chains", str(NUM_CHAINS), "--ep-len", str(EP_LEN),
            "--out", str(out), "--no-progress", *extra]


@pytest.fixture(scope="module")
def ray_instance():
    pytest.importorskip("ray", reason="Ray is not installed: pip install 'susie_bench[ray]'")
    from susie_bench.ray_cluster import connected

    path = os.pathsep.join(p for p in (str(Path(__file__).parent), os.environ.get("PYTHONPATH")) if p)
    with connected(num_cpus=2, runtime_env={"env_vars": {"PYTHONPATH": path}}) as ray:
        yield ray
    assert not ray.is_initialized()


@pytest.fixture(scope="module")
def local_reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "run"
    assert main(run_args(out)) == 0
    return out


def test_ray_records_equal_the_local_backend(ray_instance, local_reference, tmp_path, capsys):
    out = tmp_path / "ray"
    assert main(run_args(out, "--backend", "ray")) == 0
    assert (out / CHAINS_FILE).read_bytes() == (local_reference / CHAINS_FILE).read_bytes()
    assert comparable(out) == comparable(local_reference)
    results = json.loads((out / RESULTS_FILE).read_text())
    assert results["backend"] == "ray" and results["complete"] is True
    # Grouping chains into tasks (a lockstep batch each) changes nothing either.
    grouped = evaluate("scripted", ENV, NUM_CHAINS, ep_len=EP_LEN, backend=RayBackend(chains_per_task=2),
                       out_dir=tmp_path / "grouped", progress=False)
    assert (tmp_path / "grouped" / CHAINS_FILE).read_bytes() == (local_reference / CHAINS_FILE).read_bytes()
    assert grouped.results["avg_seq_len"] == json.loads((local_reference / RESULTS_FILE).read_text())["avg_seq_len"]


def test_resume_after_an_interrupted_ray_run(ray_instance, local_reference, tmp_path, monkeypatch):
    out = tmp_path / "interrupted"
    append = RunDirectory.append_chain
    appended = []

    def append_then_interrupt(self, record):
        append(self, record)
        appended.append(record["chain"])
        if len(appended) == 2:
            raise KeyboardInterrupt  # Ctrl-C in the driver while chains are in flight

    monkeypatch.setattr(RunDirectory, "append_chain", append_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        evaluate("scripted", ENV, NUM_CHAINS, ep_len=EP_LEN, backend="ray", workers=2, out_dir=out, progress=False)
    monkeypatch.undo()
    assert len((out / CHAINS_FILE).read_text().splitlines()) == 2
    assert json.loads((out / RESULTS_FILE).read_text())["complete"] is False

    assert main(run_args(out, "--backend", "ray", "--resume")) == 0
    assert (out / CHAINS_FILE).read_bytes() == (local_reference / CHAINS_FILE).read_bytes()
    assert comparable(out) == comparable(local_reference)


def test_single_task_on_ray_equals_local(ray_instance, tmp_path):
    local, ray = tmp_path / "local", tmp_path / "ray"
    evaluate_single_task("scripted", ENV, 2, ep_len=EP_LEN, out_dir=local, progress=False)
    result = evaluate_single_task("scripted", ENV, 2, ep_len=EP_LEN, backend="ray", out_dir=ray, progress=False)
    assert (ray / CHAINS_FILE).read_bytes() == (local / CHAINS_FILE).read_bytes()
    assert comparable(ray) == comparable(local)
    assert result.results["protocol"] == "single-task" and result.results["backend"] == "ray"


class DiesOnceAgent(RandomAgent):
    """The random agent, except that its worker process dies at the 10th step of chain
    ``chain`` (told by ``seed``) the first time, leaving ``marker`` behind."""

    def __init__(self, marker: str, chain_seed: int) -> None:
        super().__init__()
        self.marker, self.chain_seed, self.steps = marker, chain_seed, 0

    def seed(self, seed: int) -> None:
        super().seed(seed)
        self.steps, self.doomed = 0, seed == self.chain_seed and not os.path.exists(self.marker)

    def act(self, obs):
        self.steps += 1
        if self.doomed and self.steps == 10:
            Path(self.marker).touch()
            os._exit(1)  # the worker is lost: no exception, no record
        return super().act(obs)


@pytest.fixture
def pickle_this_module_by_value(ray_instance):
    """Ray workers cannot import this test module: send its classes themselves."""
    ray_instance.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    ray_instance.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


def doomed_agent(tmp_path: Path, chain: int) -> DiesOnceAgent:
    from susie_bench.evaluation.chain_runner import ChainSeeds

    return DiesOnceAgent(str(tmp_path / "died"), ChainSeeds.derive(0, chain).agent)


@pytest.mark.slow
def test_a_lost_worker_costs_only_a_rerun_of_its_chains(ray_instance, pickle_this_module_by_value, tmp_path):
    reference = evaluate("random", ENV, NUM_CHAINS, ep_len=EP_LEN, progress=False)
    out = tmp_path / "ray"
    agent = doomed_agent(tmp_path, chain=3)
    result = evaluate(agent, ENV, NUM_CHAINS, ep_len=EP_LEN, backend="ray", out_dir=out, progress=False)
    assert (tmp_path / "died").exists(), "the worker should have died once"
    assert result.chains == reference.chains
    assert result.results["complete"] is True

    # Without retries the loss fails the run, resumably.
    (tmp_path / "died").unlink()
    with pytest.raises(WorkerError, match="chains 3"):
        evaluate(agent, ENV, NUM_CHAINS, ep_len=EP_LEN, backend=RayBackend(max_retries=0),
                 out_dir=tmp_path / "no-retries", progress=False)
    resumed = evaluate(agent, ENV, NUM_CHAINS, ep_len=EP_LEN, backend="ray", out_dir=tmp_path / "no-retries",
                       resume=True, progress=False)
    assert resumed.chains == reference.chains


def test_ray_backend_without_ray_is_a_settings_error(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails, installed or not
    with pytest.raises(RunConfigError, match=r"pip install 'susie_bench\[ray\]'"):
        evaluate("random", ENV, 1, ep_len=2, backend="ray", progress=False)
    assert main(run_args(tmp_path / "out", "--backend", "ray", agent="random")) == 2


@pytest.mark.slow
def test_ray_collection_writes_the_local_bytes(ray_instance, tmp_path):
    from susie_bench.collection.calvin import CollectConfig, collect_split
    from test_data import SMALL, assert_same_files

    collect_split(tmp_path / "local", CollectConfig(**SMALL), progress=False)
    collect_split(tmp_path / "ray", CollectConfig(**SMALL), backend="ray", workers=2, progress=False)
    assert_same_files(tmp_path / "ray", tmp_path / "local")
