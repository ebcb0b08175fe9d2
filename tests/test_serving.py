"""Served policies: the wire codec against openpi's, the server's protocol and robustness, and the
remote agent through the harness (the same chain records as in process)."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect
from websockets.sync.server import serve

from susie_bench.agents.remote import RemoteAgent, RemoteAgentError, resize_with_pad
from susie_bench.evaluation import AgentError, RunConfigError, evaluate
from susie_bench.evaluation.rundir import CHAINS_FILE, RESULTS_FILE
from susie_bench.serving import PolicyServer
from susie_bench.wire import codec
from susie_bench.wire.protocol import CONTROL_KEY, PROTOCOL, control

TESTS = Path(__file__).parent


def openpi_client():
    """openpi's own client modules (installed with ``pip install --no-deps openpi-client``, as
    ``.ci/run`` does: its numpy<2 pin is the only thing it would bring); CI must have them."""
    if os.environ.get("CI"):
        import openpi_client  # noqa: F401
    return pytest.importorskip("openpi_client", reason="pip install --no-deps openpi-client")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def chains_of(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / CHAINS_FILE).read_text().splitlines()]


# -- the codec ----------------------------------------------------------------------------------
ARRAYS = [
    np.arange(24, dtype=np.uint8).reshape(2, 4, 3),
    np.linspace(-1, 1, 7, dtype=np.float32),
    np.array([[1.5, np.inf], [-0.0, 3]], dtype=np.float64),
    np.zeros((0, 3), dtype=np.int16),
    np.array(True),
    np.arange(12, dtype=">i4").reshape(3, 4)[:, ::2],  # big-endian, not contiguous
]


@pytest.mark.parametrize("array", ARRAYS, ids=lambda a: f"{a.dtype}{a.shape}")
def test_codec_round_trips_arrays_exactly(array):
    message = {"obs": {"x": array}, "list": [array, 1, "s"], "scalar": np.float32(2.5), "n": np.int64(-3)}
    back = codec.unpackb(codec.packb(message))
    assert back["obs"]["x"].dtype == array.dtype and back["obs"]["x"].shape == array.shape
    np.testing.assert_array_equal(back["obs"]["x"], array)
    np.testing.assert_array_equal(back["list"][0], array)
    assert back["scalar"] == np.float32(2.5) and type(back["scalar"]) is np.float32
    assert back["n"] == -3 and type(back["n"]) is np.int64
    back["obs"]["x"][...] = 0  # the receiver's arrays are writable


@pytest.mark.parametrize("value", [np.array([object()]), np.array([1 + 2j]), np.zeros(2, dtype=[("a", "i4")]), {1, 2}])
def test_codec_refuses_what_it_cannot_send_without_pickle(value):
    with pytest.raises(codec.CodecError):
        codec.packb({"x": value})


@pytest.mark.parametrize("frame", [
    b"\xc1",  # never used in msgpack
    codec.packb({"x": np.zeros(3)})[:-5],  # truncated
    codec.packb({b"__ndarray__": True, b"data": b"\0" * 5, b"dtype": "<f8", b"shape": [2]}),  # wrong size
    codec.packb({b"__ndarray__": True, b"data": b"", b"dtype": "|O", b"shape": [0]}),  # object dtype
    codec.packb({b"__ndarray__": True, b"data": b"", b"dtype": "nonsense", b"shape": [0]}),
])
def test_codec_rejects_bad_frames_with_one_error_type(frame):
    with pytest.raises(codec.CodecError):
        codec.unpackb(frame)


def test_codec_is_wire_compatible_with_openpi():
    openpi_client()
    from openpi_client import msgpack_numpy

    message = {"observation/image": ARRAYS[0], "state": ARRAYS[2], "prompt": "open the drawer",
               "nested": [{"a": ARRAYS[1]}], "scalar": np.float32(0.25)}
    for encode, decode in ((codec.packb, msgpack_numpy.unpackb), (msgpack_numpy.packb, codec.unpackb)):
        back = decode(encode(message))
        for key in ("observation/image", "state"):
            assert back[key].dtype == message[key].dtype
            np.testing.assert_array_equal(back[key], message[key])
        np.testing.assert_array_equal(back["nested"][0]["a"], ARRAYS[1])
        assert back["prompt"] == "open the drawer" and back["scalar"] == np.float32(0.25)
    assert codec.packb(message) == msgpack_numpy.packb(message)  # the very same bytes


# -- the server -----------------------------------------------------------------------------------
@pytest.fixture
def random_server():
    with PolicyServer("random", env_id="calvin-D", port=0) as server:
        yield server


def test_metadata_declares_what_a_client_needs(random_server):
    with connect(random_server.url) as ws:
        metadata = codec.unpackb(ws.recv())
    assert metadata["protocol"] == PROTOCOL and metadata["env"] == "susie_bench/CalvinD-v0"
    assert metadata["action"]["convention"] == "calvin-relative" and metadata["action"]["dim"] == 7
    assert metadata["action"]["gripper"] and metadata["action"]["units"] and metadata["control_hz"] == 30
    assert metadata["chunk_size"] == 1 and metadata["instruction_key"] == "prompt"
    assert metadata["observation"] == {"robot_obs": {"shape": [15], "dtype": "float64"},
                                       "scene_obs": {"shape": [24], "dtype": "float64"}}  # random: state only
    with PolicyServer("random", env_id="widowx-B", port=0) as widowx:
        with connect(widowx.url) as ws:
            widowx_meta = codec.unpackb(ws.recv())
    assert widowx_meta["action"]["convention"] == "bridge-delta" and widowx_meta["control_hz"] == 5
    assert widowx_meta["action"]["high"][6] == 1.0 and widowx_meta["observation"]["robot_obs"]["shape"] == [14]


def test_health_check_and_loopback_default(random_server):
    assert random_server.host == "127.0.0.1"
    with urllib.request.urlopen(f"http://127.0.0.1:{random_server.port}/healthz", timeout=10) as answer:
        assert answer.status == 200 and answer.read() == b"OK\n"


def test_openpi_client_drives_a_served_policy_through_a_chain():
    """openpi's WebsocketClientPolicy, unchanged, against a served LCBC: each instruction of a chain
    in turn, the same actions as the agent in process."""
    openpi_client()
    import gymnasium as gym
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    from susie_bench.agents.lcbc import LCBCAgent

    local = LCBCAgent()
    env = gym.make("susie_bench/CalvinD-v0")
    obs, _ = env.reset(seed=3)
    with PolicyServer("lcbc", port=0) as server:
        policy = WebsocketClientPolicy("127.0.0.1", server.port)
        assert policy.get_server_metadata()["agent"]["checkpoints"]["checkpoint"]
        for instruction in ("open the drawer", "push the sliding door to the left", "press the button"):
            local.reset(instruction)
            for _ in range(4):
                answer = policy.infer({**obs, "prompt": instruction})
                assert answer["actions"].shape == (1, 7) and answer["server_timing"]["infer_ms"] > 0
                np.testing.assert_array_equal(answer["actions"][0], local.act(obs))
                obs, *_ = env.step(answer["actions"][0])
    env.close()


def _error_then_close(ws) -> tuple[str, int]:
    text = ws.recv(timeout=30)
    with pytest.raises(ConnectionClosed) as closed:
        ws.recv(timeout=30)
    return text, closed.value.rcvd.code


def _still_serving(server) -> None:
    with connect(server.url) as ws:
        codec.unpackb(ws.recv())
        ws.send(codec.packb({"robot_obs": np.zeros(15), "scene_obs": np.zeros(24), "prompt": "open the drawer"}))
        assert codec.unpackb(ws.recv(timeout=30))["actions"].shape == (1, 7)


@pytest.mark.parametrize("frame, expected", [
    (b"\xc1\xc1", "not a msgpack frame"),
    ("a text frame", "expected a binary msgpack frame"),
    (codec.packb([1, 2]), "expected a map"),
    (codec.packb({CONTROL_KEY: "launch"}), "unknown message kind 'launch'"),
    (codec.packb({"robot_obs": np.zeros(15)}), "instruction as a string under 'prompt'"),
    (codec.packb(control("act_batch", slots=[0], observations=[{}])), "slot 0 acts before any reset"),
    (codec.packb(control("seed", slot=-1, seed=0)), "slot must be an integer"),
])
def test_a_bad_frame_gets_the_traceback_then_1011_and_others_are_served(random_server, frame, expected):
    with connect(random_server.url) as bystander, connect(random_server.url) as ws:
        codec.unpackb(bystander.recv())
        codec.unpackb(ws.recv())
        ws.send(frame)
        text, code = _error_then_close(ws)
        assert expected in text and "Traceback" in text and code == 1011
        bystander.send(codec.packb({"robot_obs": np.zeros(15), "scene_obs": np.zeros(24), "prompt": "x"}))
        assert codec.unpackb(bystander.recv(timeout=30))["actions"].shape == (1, 7)


def test_oversized_frames_and_vanishing_clients_leave_the_server_serving():
    with PolicyServer("random", port=0, max_message_bytes=4096) as server:
        with connect(server.url) as ws:
            codec.unpackb(ws.recv())
            ws.send(codec.packb({"robot_obs": np.zeros(4096)}))
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=30)
            assert closed.value.rcvd.code == 1009
        # a client that sends half a frame and vanishes, and one that never finishes its handshake
        raw = socket.create_connection(("127.0.0.1", server.port))
        raw.sendall(b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n")
        raw.close()
        with connect(server.url) as ws:
            codec.unpackb(ws.recv())
            ws.send(codec.packb({"robot_obs": np.zeros(15)})[:4])  # a frame's first bytes, then gone
        _still_serving(server)


# -- the remote agent through the harness ---------------------------------------------------------
def test_a_served_scripted_expert_gives_the_in_process_chain_records(tmp_path):
    """Privileged: the server plans in a shadow env restored from the client's state every step."""
    local = evaluate("scripted", "calvin-D", 5, out_dir=tmp_path / "local", progress=False)
    with PolicyServer("scripted", port=0) as server:
        remote = evaluate("remote", "calvin-D", 5, agent_kwargs={"url": server.url}, out_dir=tmp_path / "remote",
                          progress=False)
    assert remote.results["obs_mode"] == local.results["obs_mode"] == "state"
    assert chains_of(tmp_path / "remote") == chains_of(tmp_path / "local")
    assert local.results["avg_seq_len"] > 2  # the comparison is not between two failures


def test_a_served_expert_runs_the_widowx_trials_as_in_process(tmp_path):
    from susie_bench.evaluation import evaluate_single_task

    common = dict(episodes=3, tasks=["eggplant_on_plate", "eggplant_in_pot"], progress=False)
    local = evaluate_single_task("scripted", "widowx-A", out_dir=tmp_path / "local", **common)
    with PolicyServer("scripted", env_id="widowx-A", port=0) as server:
        assert server.metadata["action"]["convention"] == "bridge-delta"
        evaluate_single_task("remote", "widowx-A", agent_kwargs={"url": server.url}, out_dir=tmp_path / "remote",
                             **common)
    assert chains_of(tmp_path / "remote") == chains_of(local.out_dir)
    assert local.average_success_rate > 0.5


@pytest.mark.slow
def test_a_served_lcbc_gives_the_in_process_chain_records(tmp_path):
    """The must-have as written: 5 chains of CALVIN's protocol, served against in process (the
    fast test above compares every action; this one whole chains, ~2 min on 2 cores)."""
    local = evaluate("lcbc", "calvin-D", 5, agent_kwargs={"deterministic": False}, out_dir=tmp_path / "local",
                     progress=False)
    with PolicyServer("lcbc", {"deterministic": False}, port=0) as server:
        evaluate("remote", "calvin-D", 5, agent_kwargs={"url": server.url}, out_dir=tmp_path / "remote",
                 progress=False)
    assert chains_of(tmp_path / "remote") == chains_of(tmp_path / "local")


def lockstep_actions(agents, env_id: str, steps: int, kwargs_per_slot=({}, {})):
    """Each agent's actions for the same two chains, stepped in lockstep with the first agent's."""
    import gymnasium as gym

    envs = [gym.make(env_id) for _ in kwargs_per_slot]
    observations = [env.reset(seed=slot)[0] for slot, env in enumerate(envs)]
    slots = list(range(len(envs)))
    for agent in agents:
        agent.batch_size = 8
        for slot, env in enumerate(envs):
            if hasattr(agent, "attach"):
                agent.attach(env.unwrapped, slot=slot)
            agent.seed(1000 + slot, slot=slot)
            agent.reset(["open the drawer", "lift the red block"][slot], slot=slot)
    trace = [[] for _ in agents]
    for _ in range(steps):
        actions = [np.asarray(agent.act_batch(observations, slots)) for agent in agents]
        for mine, action in zip(trace, actions):
            mine.append(action)
        observations = [env.step(a)[0] for env, a in zip(envs, actions[0])]
    for env in envs:
        env.close()
    return [np.stack(t) for t in trace]


def test_a_served_lcbc_acts_as_in_process_bit_for_bit():
    """Sampled LCBC: the seeds reach the server's slots, and padding makes rows independent."""
    from susie_bench.agents import make_agent

    with PolicyServer("lcbc", {"deterministic": False}, port=0) as server:
        remote = RemoteAgent(server.url)
        local, served = lockstep_actions([make_agent("lcbc", deterministic=False), remote],
                                         "susie_bench/CalvinD-v0", 12)
        remote.close()
    np.testing.assert_array_equal(served, local)
    assert np.abs(np.diff(local, axis=0)).max() > 0  # it moves: not a comparison of two constants


def test_two_workers_share_one_server(tmp_path):
    local = evaluate("scripted", "calvin-D", 4, out_dir=tmp_path / "local", progress=False)
    with PolicyServer("scripted", port=0) as server:
        evaluate("remote", "calvin-D", 4, workers=2, agent_kwargs={"url": server.url}, out_dir=tmp_path / "remote",
                 progress=False)
    assert chains_of(tmp_path / "remote") == chains_of(local.out_dir)


def _serve(port: int, die_after_acts: int = 0) -> subprocess.Popen:
    command = [sys.executable, "-m", "susie_bench.cli", "serve", "--agent", "served_agents:DyingScriptedAgent",
               "--port", str(port)]
    process = subprocess.Popen(command, cwd=TESTS, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "DIE_AFTER_ACTS": str(die_after_acts)})
    line = process.stdout.readline()
    assert line.startswith("serving"), process.stderr.read()
    return process


def test_a_server_killed_mid_run_fails_it_cleanly_and_resume_completes_it(tmp_path):
    port, out = free_port(), tmp_path / "remote"
    run = [sys.executable, "-m", "susie_bench.cli", "run", "--agent", "remote", "--agent-kwarg",
           f"url=ws://127.0.0.1:{port}", "--agent-kwarg", "connect_timeout=5", "--env", "calvin-D",
           "--num-chains", "6", "--out", str(out), "--no-progress"]
    server = _serve(port, die_after_acts=1500)  # a few chains in
    try:
        failed = subprocess.run(run, capture_output=True, text=True, timeout=300)
    finally:
        server.wait(timeout=60)
    assert server.returncode == 9  # it really died
    assert failed.returncode == 1, failed.stderr
    assert "closed the connection" in failed.stderr and "--resume" in failed.stderr
    results = json.loads((out / RESULTS_FILE).read_text())
    assert results["complete"] is False and 0 < results["num_chains_scored"] < 6
    server = _serve(port)
    try:
        resumed = subprocess.run([*run, "--resume"], capture_output=True, text=True, timeout=300)
    finally:
        server.terminate()
        server.wait(timeout=60)
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads((out / RESULTS_FILE).read_text())["complete"] is True
    local = evaluate("scripted", "calvin-D", 6, out_dir=tmp_path / "local", progress=False)
    assert chains_of(out) == chains_of(local.out_dir)


def test_remote_agent_refuses_an_env_the_server_does_not_fit(tmp_path):
    import gymnasium as gym

    from susie_bench.evaluation import evaluate_single_task
    from susie_bench.wire.protocol import env_mismatches

    with PolicyServer("lcbc", env_id="calvin-D", port=0) as server:
        with pytest.raises(AgentError, match="does not fit this env: the server's actions are 'calvin-relative'"):
            evaluate_single_task("remote", "widowx-A", 1, agent_kwargs={"url": server.url}, out_dir=tmp_path / "w",
                                 progress=False)
        assert (tmp_path / "w" / CHAINS_FILE).read_text().count("\n") == 1  # the first episode's error, no step
        small = gym.make("susie_bench/CalvinD-v0", static_size=96)
        assert env_mismatches(server.metadata, small) == [
            "observation 'rgb_static': the server expects uint8 (200, 200, 3), the env gives uint8 (96, 96, 3)"]
        small.close()


def test_remote_agent_without_a_server_is_a_run_config_error(tmp_path):
    with pytest.raises(RunConfigError, match="no policy server answered"):
        evaluate("remote", "calvin-D", 1, agent_kwargs={"url": f"ws://127.0.0.1:{free_port()}",
                                                       "connect_timeout": 0.5}, out_dir=tmp_path / "x")
    assert not (tmp_path / "x").exists()


# -- servers that are not ours ---------------------------------------------------------------------
@contextlib.contextmanager
def openpi_style_server(answer):
    """Another stack's server, written as openpi's ``websocket_policy_server.py`` is: its own
    metadata, then ``answer(obs, calls)`` for each plain observation frame (None: no answer).
    Yields its URL and the frames it got, with the connection each came on."""
    frames: list[tuple[int, dict]] = []

    def handler(ws):
        ws.send(codec.packb({"policy": "chunky", "action_horizon": 3}))
        calls = 0
        while True:
            try:
                obs = codec.unpackb(ws.recv())
            except ConnectionClosed:
                return
            frames.append((id(ws), obs))
            calls += 1
            reply = answer(obs, calls)
            if reply is not None:
                ws.send(codec.packb(reply))

    with serve(handler, "127.0.0.1", 0, compression=None, max_size=None) as server:
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        yield f"ws://127.0.0.1:{server.socket.getsockname()[1]}", frames
        server.shutdown()


def chunk_of_three(obs, calls):
    """Three 8-d actions numbered by the connection's call count: 1.1, 1.2, 1.3, then 2.1, ..."""
    chunk = np.zeros((3, 8), np.float32)
    chunk[:, 0] = [calls + 0.1, calls + 0.2, calls + 0.3]
    return {"actions": chunk}


CALVIN_OBS = {"rgb_static": np.full((200, 200, 3), 7, np.uint8), "rgb_gripper": np.full((84, 84, 3), 9, np.uint8),
              "robot_obs": np.arange(15.0), "scene_obs": np.zeros(24)}


def test_remote_agent_runs_another_stacks_server_through_an_adapter():
    with openpi_style_server(chunk_of_three) as (url, frames):
        _run_chunks_through_pi0_adapter(url, frames, CALVIN_OBS)


def _run_chunks_through_pi0_adapter(url, frames, obs):
    agent = RemoteAgent(url, adapter="pi0", action_horizon=2)
    assert agent.metadata == {"policy": "chunky", "action_horizon": 3} and not agent.ours
    for slot in (0, 1):  # one connection per chain slot, as openpi's servers hold one chain each
        agent.reset("open the drawer", slot=slot)
    actions = [agent.act_batch([obs, obs], [0, 1]) for _ in range(5)]
    assert [a[0, 0] for a in actions] == pytest.approx([1.1, 1.2, 2.1, 2.2, 3.1])  # 2 of each chunk of 3
    assert all(a.shape == (2, 7) for a in actions)  # pi0's 8-d actions cut to the env's 7
    assert len(frames) == 6 and len({c for c, _ in frames}) == 2
    sent = frames[0][1]
    assert set(sent) == {"observation/image", "observation/wrist_image", "observation/state", "prompt"}
    assert sent["prompt"] == "open the drawer" and sent["observation/image"].shape == (224, 224, 3)
    agent.reset("close the drawer", slot=0)  # a new instruction drops what is left of the chunk
    assert agent.act_batch([obs], [0])[0, 0] == pytest.approx(4.1)
    agent.close()


def test_remote_agent_times_out_on_a_server_that_does_not_answer():
    with openpi_style_server(lambda obs, calls: None) as (url, _):
        agent = RemoteAgent(url, timeout=0.5)
        agent.reset("open the drawer")
        started = time.monotonic()
        with pytest.raises(RemoteAgentError, match="did not answer an observation within 0.5 s"):
            agent.act_batch([CALVIN_OBS], [0])
        assert time.monotonic() - started < 5
        agent.close()


def test_adapters_map_our_observation_onto_another_servers_keys():
    from susie_bench.agents.remote import Pi0Adapter

    frame = Pi0Adapter().observation(CALVIN_OBS, "open the drawer")
    assert set(frame) == {"observation/image", "observation/wrist_image", "observation/state", "prompt"}
    assert frame["observation/image"].shape == (224, 224, 3) and frame["observation/state"].dtype == np.float32
    padded = resize_with_pad(np.full((100, 200, 3), 255, np.uint8), 224)
    assert padded[:50].max() == 0 and padded[112].min() == 255  # letterboxed, not stretched


# -- LeRobot policies -----------------------------------------------------------------------------
def test_lerobot_policy_agent_builds_lerobots_batch():
    from susie_bench.agents.lerobot_policy import LeRobotPolicyAgent

    agent = LeRobotPolicyAgent("served_agents:TinyLeRobotPolicy")
    agent.reset("open the drawer")
    action = agent.act(CALVIN_OBS)
    batch = agent.policy.batches[-1]
    assert action.shape == (7,) and np.all(np.abs(action) < 1)
    assert set(batch) == {"task", "observation.images.static", "observation.state"}  # only what it declares
    assert batch["task"] == ["open the drawer"]
    assert tuple(batch["observation.images.static"].shape) == (1, 3, 32, 32)  # resized to its input
    assert float(batch["observation.images.static"].max()) == pytest.approx(7 / 255)
    assert batch["observation.state"].dtype.is_floating_point and tuple(batch["observation.state"].shape) == (1, 15)
    with pytest.raises(TypeError, match="no select_action"):
        LeRobotPolicyAgent("served_agents:DyingScriptedAgent")


def test_a_served_lerobot_policy_acts_as_in_process():
    from susie_bench.agents import make_agent

    kwargs = {"policy": "served_agents:TinyLeRobotPolicy"}
    with PolicyServer("lerobot", kwargs, port=0) as server:
        remote = RemoteAgent(server.url)
        assert remote.metadata["batching"] is False  # each slot gets its own policy on the server
        local, served = lockstep_actions([LocalSlots(lambda: make_agent("lerobot", **kwargs)), remote],
                                         "susie_bench/CalvinD-v0", 10)
        remote.close()
    np.testing.assert_array_equal(served, local)
    assert np.abs(np.diff(local, axis=0)).max() > 0


class LocalSlots:
    """Non-batching agents, one per slot, behind the batching interface (as the server holds them)."""

    def __init__(self, build):
        self.build, self.agents = build, {}

    def _agent(self, slot):
        return self.agents.setdefault(slot, self.build())

    def seed(self, seed, slot=0):
        self._agent(slot).seed(seed)

    def reset(self, instruction, slot=0):
        self._agent(slot).reset(instruction)

    def act_batch(self, observations, slots):
        return np.stack([self._agent(slot).act(obs) for obs, slot in zip(observations, slots)])


def test_serving_and_the_client_import_no_torch():
    """So a server can run in another stack's venv (lerobot's) with the env core alone."""
    code = ("import sys, susie_bench.serving, susie_bench.agents.remote, susie_bench.agents.lerobot_policy; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_connection_lost_between_chains_is_reopened_and_one_lost_mid_chain_fails(tmp_path):
    import gymnasium as gym

    port = free_port()
    env = gym.make("susie_bench/CalvinD-v0", obs_mode="state")
    obs, _ = env.reset(seed=0)
    server = PolicyServer("random", port=port).start()
    agent = RemoteAgent(server.url, connect_timeout=10)
    agent.batch_size = 2
    for slot in (0, 1):
        agent.attach(env.unwrapped, slot=slot)
        agent.seed(slot, slot=slot)
        agent.reset("open the drawer", slot=slot)
    agent.act_batch([obs, obs], [0, 1])
    server.shutdown()  # the server goes away, taking its connections with it
    with PolicyServer("random", port=port) as restarted:
        deadline = time.monotonic() + 10
        while agent._conns[0].open and time.monotonic() < deadline:
            time.sleep(0.05)
        agent.attach(env.unwrapped, slot=0)  # a new chain in slot 0: re-opened, transparently
        agent.seed(7, slot=0)
        agent.reset("open the drawer", slot=0)
        assert agent.act_batch([obs], [0]).shape == (1, 7)
        with pytest.raises(RemoteAgentError, match=r"re-opened while slots \[1\] were mid-chain"):
            agent.act_batch([obs, obs], [0, 1])  # slot 1's chain lived on the old connection
        agent.close()
        assert restarted.port == port
    env.close()
