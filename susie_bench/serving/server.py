"""``PolicyServer``: any susie_bench agent behind a websocket, in openpi's policy protocol.

    susie-bench serve --agent lcbc --env calvin-D --port 8000
    susie-bench run --agent remote --agent-kwarg url=ws://127.0.0.1:8000 --env calvin-D --num-chains 100 ...

The frames and messages are :mod:`susie_bench.wire.protocol`'s. Every connection gets agents of
its own, built from the served name and arguments when it opens, so clients never share state:
one agent holds all of a connection's chain slots if it batches (``act_batch``), else each slot
gets its own. A plain openpi client (``openpi_client.WebsocketClientPolicy``) is one chain in
slot 0. Privileged agents (the scripted experts, which plan from the simulator) are served
too: the client sends its env's exact state (``get_state()``) with every observation and the
server restores it into a shadow env of its own, which it hands to the agent's ``attach``.

A frame that cannot be handled (bad msgpack, an unknown message, an agent that raises) gets the
traceback as a text frame, then the connection closes with code 1011, as openpi's server does;
an oversized frame closes it with 1009. Other connections are not affected.
"""

from __future__ import annotations

import http
import logging
import threading
import time
import traceback
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.frames import CloseCode
from websockets.sync.server import Server, ServerConnection, serve

import susie_bench
from susie_bench.agents.base import DEFAULT_BATCH_SIZE, InstructionRefused, agent_obs_mode, is_batch_agent
from susie_bench.agents.registry import agent_target, load_agent_class, make_agent
from susie_bench.envs import resolve_env_id
from susie_bench.provenance import model_dir_sha256
from susie_bench.wire import codec
from susie_bench.wire.protocol import (
    ACTION_CONVENTIONS,
    CONTROL_KEY,
    HEALTH_PATH,
    INSTRUCTION_KEY,
    PROTOCOL,
    ProtocolError,
    action_convention,
    observation_spec,
)

log = logging.getLogger(__name__)

DEFAULT_HOST = "127.0.0.1"  # loopback: serving to the network is a choice to make explicitly
DEFAULT_PORT = 8000
DEFAULT_MAX_MESSAGE_BYTES = 64 * 2**20  # a lockstep batch of 8 CALVIN observations is ~1.2 MB


def describe_served(agent: str, agent_kwargs: Mapping[str, Any], env_id: str) -> dict[str, Any]:
    """The metadata a server of ``agent`` for ``env_id`` sends on connect."""
    env_id = resolve_env_id(env_id)
    agent_cls = load_agent_class(agent)
    obs_mode = agent_obs_mode(agent_cls)
    env = gym.make(env_id, obs_mode=obs_mode)
    try:
        observation = observation_spec(env.observation_space)
        low, high = env.action_space.low.tolist(), env.action_space.high.tolist()
    finally:
        env.close()
    convention = action_convention(env_id)
    model_dirs = agent_cls.model_dirs(**agent_kwargs) if hasattr(agent_cls, "model_dirs") else {}
    batching = is_batch_agent(agent_cls)
    return {
        "protocol": PROTOCOL,
        "server": f"susie_bench {susie_bench.__version__}",
        "agent": {
            "name": agent, "target": agent_target(agent), "kwargs": dict(agent_kwargs),
            "checkpoints": {option: model_dir_sha256(path) for option, path in model_dirs.items()},
        },
        "env": env_id,
        "action": {"convention": convention, "dim": len(low), "low": low, "high": high,
                   **ACTION_CONVENTIONS[convention]},
        "control_hz": ACTION_CONVENTIONS[convention]["control_hz"],
        "chunk_size": 1,  # one action per answer: the agents chunk and ensemble on their own
        "observation": observation,
        "obs_mode": obs_mode,
        "instruction_key": INSTRUCTION_KEY,
        "batching": batching,
        "batch_size": getattr(agent_cls, "batch_size", DEFAULT_BATCH_SIZE) if batching else 1,
        "privileged": callable(getattr(agent_cls, "attach", None)),
    }


class _Session:
    """One connection's agents, shadow envs and instructions."""

    def __init__(self, agent: str, agent_kwargs: Mapping[str, Any], metadata: Mapping[str, Any]) -> None:
        self._agent_name, self._agent_kwargs = agent, dict(agent_kwargs)
        self.privileged = bool(metadata["privileged"])
        self.batch_size = int(metadata["batch_size"])
        self._batch_agent = self._build() if metadata["batching"] else None  # else one agent per slot
        if self._batch_agent is not None:
            self._batch_agent.batch_size = self.batch_size
        self._slot_agents: dict[int, Any] = {}
        self._shadows: dict[int, gym.Env] = {}
        self._instructions: dict[int, str] = {}

    def _build(self) -> Any:
        return make_agent(self._agent_name, **self._agent_kwargs)

    def close(self) -> None:
        for env in self._shadows.values():
            env.close()
        self._shadows.clear()

    # -- calls on the agents, by slot --------------------------------------------------------
    def _agent(self, slot: int) -> Any:
        if self._batch_agent is not None:
            return self._batch_agent
        if slot not in self._slot_agents:
            self._slot_agents[slot] = self._build()
        return self._slot_agents[slot]

    def _call(self, method: str, slot: int, *args: Any) -> Any:
        """``method(*args)`` on the slot's agent (with ``slot=`` for the one batching agent)."""
        slot_kwargs = {"slot": slot} if self._batch_agent is not None else {}
        return getattr(self._agent(slot), method)(*args, **slot_kwargs)

    def _has(self, method: str, slot: int) -> bool:
        return callable(getattr(self._agent(slot), method, None))

    def _slot(self, value: Any) -> int:
        limit = self.batch_size if self._batch_agent is not None else None
        if not isinstance(value, int) or isinstance(value, bool) or value < 0 or (limit and value >= limit):
            raise ProtocolError(f"slot must be an integer in [0, {limit or 'inf'}), got {value!r}")
        return value

    def _restore(self, slot: int, state: Any) -> None:
        if slot not in self._shadows:
            raise ProtocolError(f"slot {slot}: a privileged agent needs an attach message before it acts")
        self._shadows[slot].unwrapped.reset(options={"state": np.asarray(state)})

    # -- messages -----------------------------------------------------------------------------
    def handle(self, message: Any) -> dict[str, Any]:
        if not isinstance(message, dict):
            raise ProtocolError(f"expected a map, got {type(message).__name__}")
        kind = message.get(CONTROL_KEY)
        if kind is None:
            return self._plain(message)
        handler = getattr(self, f"_on_{kind}", None) if isinstance(kind, str) else None
        if handler is None:
            raise ProtocolError(f"unknown message kind {kind!r}")
        return handler(message)

    def _on_configure(self, message: dict) -> dict[str, Any]:
        size = message.get("batch_size")
        if not isinstance(size, int) or size < 1:
            raise ProtocolError(f"configure: batch_size must be an integer >= 1, got {size!r}")
        self.batch_size = size
        if self._batch_agent is not None:
            self._batch_agent.batch_size = size
        return {"ok": True}

    def _on_seed(self, message: dict) -> dict[str, Any]:
        slot, seed = self._slot(message.get("slot")), message.get("seed")
        if not isinstance(seed, int) or seed < 0:
            raise ProtocolError(f"seed must be an integer >= 0, got {seed!r}")
        if self._has("seed", slot):
            self._call("seed", slot, seed)
        return {"ok": True}

    def _on_attach(self, message: dict) -> dict[str, Any]:
        slot = self._slot(message.get("slot"))
        if not self.privileged:
            raise ProtocolError("attach: the served agent is not privileged")
        env_id = message.get("env_id")
        if not isinstance(env_id, str):
            raise ProtocolError(f"attach: env_id must be a registered env id, got {env_id!r}")
        shadow = self._shadows.get(slot)
        if shadow is None or shadow.spec.id != env_id:
            if shadow is not None:
                shadow.close()
            shadow = self._shadows[slot] = gym.make(env_id, obs_mode="state")
        self._restore(slot, message.get("state"))
        self._call("attach", slot, shadow.unwrapped)
        return {"ok": True}

    def _on_reset(self, message: dict) -> dict[str, Any]:
        slot, instruction = self._slot(message.get("slot")), message.get("instruction")
        if not isinstance(instruction, str):
            raise ProtocolError(f"reset: instruction must be a string, got {instruction!r}")
        try:
            self._call("reset", slot, instruction)
        except InstructionRefused as e:  # the harness scores this as a failed instruction
            return {"ok": False, "refused": str(e)}
        self._instructions[slot] = instruction
        return {"ok": True}

    def _on_act_batch(self, message: dict) -> dict[str, Any]:
        observations, slots = message.get("observations"), message.get("slots")
        if not isinstance(observations, list) or not isinstance(slots, list) or len(observations) != len(slots):
            raise ProtocolError("act_batch: observations and slots must be lists of the same length")
        if not observations:
            raise ProtocolError("act_batch: no observations")
        slots = [self._slot(s) for s in slots]
        if len(set(slots)) != len(slots):
            raise ProtocolError(f"act_batch: repeated slots {slots}")
        if not all(isinstance(obs, dict) for obs in observations):
            raise ProtocolError("act_batch: every observation must be a map")
        if self.privileged:
            states = message.get("states")
            if not isinstance(states, list) or len(states) != len(slots):
                raise ProtocolError("act_batch: a privileged agent needs one state per observation")
            for slot, state in zip(slots, states):
                self._restore(slot, state)
        started = time.perf_counter()
        actions = self._act(observations, slots)
        return {"actions": actions[:, None], "server_timing": {"infer_ms": 1000 * (time.perf_counter() - started)}}

    def _act(self, observations: Sequence[dict], slots: Sequence[int]) -> np.ndarray:
        for slot in slots:
            if slot not in self._instructions:
                raise ProtocolError(f"slot {slot} acts before any reset (instruction)")
        if self._batch_agent is not None:
            return np.asarray(self._batch_agent.act_batch(list(observations), list(slots)))
        return np.stack([np.asarray(self._call("act", slot, obs)) for obs, slot in zip(observations, slots)])

    def _plain(self, message: dict) -> dict[str, Any]:
        """openpi's infer: an observation with its instruction, for slot 0."""
        if self.privileged:
            raise ProtocolError("the served agent is privileged: it needs susie_bench's attach and act_batch "
                                "messages with the env's state (use --agent remote), not plain observations")
        observation = dict(message)
        instruction = observation.pop(INSTRUCTION_KEY, None)
        if not isinstance(instruction, str):
            raise ProtocolError(f"an observation needs its instruction as a string under {INSTRUCTION_KEY!r}")
        if self._instructions.get(0) != instruction:
            answer = self._on_reset({"slot": 0, "instruction": instruction})
            if not answer["ok"]:
                raise InstructionRefused(answer["refused"])
        started = time.perf_counter()
        actions = self._act([observation], [0])
        return {"actions": actions, "server_timing": {"infer_ms": 1000 * (time.perf_counter() - started)}}


class PolicyServer:
    """Serves ``agent`` (a registered name or ``module:Class``, built with ``agent_kwargs``) for
    ``env_id``'s observations and actions. ``port=0`` picks a free port (see :attr:`port`).

    Use as a context manager, or call :meth:`start` and :meth:`shutdown`; :meth:`serve_forever`
    blocks.
    """

    def __init__(self, agent: str, agent_kwargs: Mapping[str, Any] | None = None, env_id: str = "calvin-D",
                 host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES) -> None:
        self.agent, self.agent_kwargs = agent, dict(agent_kwargs or {})
        self.metadata = describe_served(agent, self.agent_kwargs, env_id)
        # Build one agent now, so that bad arguments or weights fail the server, not the first client.
        _Session(agent, self.agent_kwargs, self.metadata).close()
        self._packed_metadata = codec.packb(self.metadata)
        self._server: Server = serve(
            self._handle, host, port, process_request=self._health, compression=None,
            max_size=max_message_bytes,
        )
        self.host, self.port = self._server.socket.getsockname()[:2]
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def serve_forever(self) -> None:
        self._server.serve_forever()

    def start(self) -> PolicyServer:
        """Serve in a background thread."""
        self._thread = threading.Thread(target=self.serve_forever, name="susie-bench-policy-server", daemon=True)
        self._thread.start()
        return self

    def shutdown(self) -> None:
        self._server.shutdown()
        if self._thread is not None:
            self._thread.join()

    def __enter__(self) -> PolicyServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    @staticmethod
    def _health(connection: ServerConnection, request: Any) -> Any:
        if request.path == HEALTH_PATH:
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        return None

    def _handle(self, connection: ServerConnection) -> None:
        peer = connection.remote_address
        log.info("connection from %s", peer)
        try:
            session = _Session(self.agent, self.agent_kwargs, self.metadata)
        except Exception:
            self._fail(connection, "building the agent")
            return
        try:
            connection.send(self._packed_metadata)
            while True:
                frame = connection.recv()
                try:
                    if isinstance(frame, str):
                        raise ProtocolError("expected a binary msgpack frame, got a text frame")
                    connection.send(codec.packb(session.handle(codec.unpackb(frame))))
                except ConnectionClosed:
                    raise
                except Exception:
                    self._fail(connection, "handling a frame")
                    return
        except ConnectionClosed:
            log.info("connection from %s closed", peer)
        finally:
            session.close()

    @staticmethod
    def _fail(connection: ServerConnection, doing: str) -> None:
        """openpi's way: the traceback as a text frame, then close with 1011."""
        text = traceback.format_exc()
        log.warning("closing %s after an error %s:\n%s", connection.remote_address, doing, text)
        try:
            connection.send(text)
            connection.close(CloseCode.INTERNAL_ERROR, "Internal server error. Traceback included in previous frame.")
        except ConnectionClosed:
            pass
