"""``RemoteAgent``: a policy served elsewhere, evaluated by the unchanged harness.

    susie-bench run --agent remote --agent-kwarg url=ws://gpu-box:8000 --env calvin-D --num-chains 100 --out results/x

Two kinds of server:

* a susie_bench server (``susie-bench serve``, :mod:`susie_bench.serving`): one connection per
  worker carries all of its chain slots (``act_batch``), privileged agents get the env's exact
  state with every observation, and the chain records are those of the same agent in process;
* any other server in openpi's protocol (openpi's ``serve_policy.py``, a LeRobot policy behind
  :mod:`susie_bench.serving.lerobot_policy`, your own): each chain slot gets a connection of
  its own and sends plain observation frames, which an *adapter* builds from ours
  (``adapter=openpi``, the default for such servers: our keys plus ``prompt``; ``adapter=pi0``:
  openpi's ``observation/image``, ``observation/wrist_image``, ``observation/state`` and
  ``prompt``; or ``adapter=my_module:MyAdapter``, see :class:`OpenpiAdapter`). Each answer's
  action chunk is executed for ``action_horizon`` steps (default: all of it) before the next
  request.

Before the first chain the agent checks the server's metadata against the env (action
convention, observation keys, shapes and dtypes) and refuses a mismatch with one message. It
waits up to ``connect_timeout`` seconds for a server to come up, and up to ``timeout`` seconds
for each answer. A connection that is gone when a chain starts is re-opened; one that breaks in
the middle of chains fails them with a :class:`RemoteAgentError` (the run is then incomplete,
and ``--resume`` reruns those chains from their start once the server is back).
"""

from __future__ import annotations

import contextlib
import time
from collections import deque
from collections.abc import Sequence
from typing import Any, Protocol

import cv2
import numpy as np
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.protocol import State
from websockets.sync.client import ClientConnection, connect

from susie_bench.agents.base import DEFAULT_BATCH_SIZE, DEFAULT_OBS_MODE, InstructionRefused, Observation
from susie_bench.agents.registry import load_object
from susie_bench.wire import codec
from susie_bench.wire.protocol import INSTRUCTION_KEY, PROTOCOL, control, env_mismatches

DEFAULT_TIMEOUT = 600.0  # seconds per answer: a CPU server making a SuSIE subgoal can take a while
DEFAULT_CONNECT_TIMEOUT = 30.0
_RETRY_EVERY = 0.25


class RemoteAgentError(RuntimeError):
    """The server could not be reached, failed, went away, or serves something the env does not fit."""


# -- adapters for servers that are not susie_bench's ---------------------------------------------
class OpenpiAdapter:
    """Maps our observation and instruction onto an openpi-protocol server's frame, and its
    answer onto our actions. This default sends our keys as they are plus ``prompt``, and
    executes ``answer["actions"]`` ((H, 7), the env's own action convention). Subclass it (or
    write any class with these members) for another server's keys."""

    obs_mode = DEFAULT_OBS_MODE  # what the env must render for observation()

    def observation(self, obs: Observation, instruction: str) -> dict[str, Any]:
        return {**obs, INSTRUCTION_KEY: instruction}

    def actions(self, answer: dict[str, Any]) -> np.ndarray:
        return np.asarray(answer["actions"])


class Pi0Adapter(OpenpiAdapter):
    """openpi's pi0 / pi0.5 policies' keys (as in openpi's LIBERO and DROID examples): the static
    and gripper images resized with padding to ``image_size`` (224) as ``observation/image`` and
    ``observation/wrist_image``, ``robot_obs`` as ``observation/state``, the instruction as
    ``prompt``; the first 7 dimensions of each answered action."""

    def __init__(self, image_size: int = 224) -> None:
        self.image_size = image_size

    def observation(self, obs: Observation, instruction: str) -> dict[str, Any]:
        return {
            "observation/image": resize_with_pad(obs["rgb_static"], self.image_size),
            "observation/wrist_image": resize_with_pad(obs["rgb_gripper"], self.image_size),
            "observation/state": np.asarray(obs["robot_obs"], dtype=np.float32),
            INSTRUCTION_KEY: instruction,
        }

    def actions(self, answer: dict[str, Any]) -> np.ndarray:
        return np.asarray(answer["actions"])[:, :7]


ADAPTERS = {"openpi": OpenpiAdapter, "pi0": Pi0Adapter}


class Adapter(Protocol):
    obs_mode: str

    def observation(self, obs: Observation, instruction: str) -> dict[str, Any]: ...

    def actions(self, answer: dict[str, Any]) -> np.ndarray: ...


def resize_with_pad(image: np.ndarray, size: int) -> np.ndarray:
    """A square ``size`` image: ``image`` scaled to fit, centred on black (openpi's
    ``image_tools.resize_with_pad``)."""
    h, w = image.shape[:2]
    scale = size / max(h, w)
    new_h, new_w = max(1, round(h * scale)), max(1, round(w * scale))
    resized = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    out = np.zeros((size, size, image.shape[2]), dtype=image.dtype)
    top, left = (size - new_h) // 2, (size - new_w) // 2
    out[top:top + new_h, left:left + new_w] = resized
    return out


def make_adapter(adapter: str | None) -> Adapter:
    if adapter is None or adapter in ADAPTERS:
        return ADAPTERS[adapter or "openpi"]()
    return load_object(adapter)()


# -- connections ----------------------------------------------------------------------------------
class _Connection:
    """One websocket to the server, with its metadata."""

    def __init__(self, url: str, connect_timeout: float, timeout: float) -> None:
        self.url, self.timeout = url, timeout
        deadline = time.monotonic() + connect_timeout
        while True:
            try:
                ws = connect(url, compression=None, max_size=None, open_timeout=max(1.0, deadline - time.monotonic()))
                break
            except InvalidURI as e:
                raise RemoteAgentError(f"url={url!r} is not a websocket URL (ws://HOST:PORT): {e}") from None
            except (OSError, TimeoutError, InvalidHandshake) as e:
                if time.monotonic() >= deadline:
                    raise RemoteAgentError(f"no policy server answered at {url} within {connect_timeout:g} s "
                                           f"({type(e).__name__}: {e})") from None
                time.sleep(_RETRY_EVERY)
        # Held open as a context (websockets >= 17.1 wants connections used that way), closed by close().
        self._context = contextlib.ExitStack()
        self._ws: ClientConnection = self._context.enter_context(ws)
        self.metadata = self._receive("the metadata")
        if not isinstance(self.metadata, dict):
            raise RemoteAgentError(f"the server at {url} sent {type(self.metadata).__name__} metadata, not a map")

    @property
    def open(self) -> bool:
        return self._ws.protocol.state is State.OPEN

    def close(self) -> None:
        self._context.close()

    def request(self, message: dict[str, Any], what: str) -> dict[str, Any]:
        try:
            self._ws.send(codec.packb(message))
        except ConnectionClosed as e:
            raise self._gone(what, e) from None
        answer = self._receive(what)
        if not isinstance(answer, dict):
            raise RemoteAgentError(f"the server at {self.url} answered {what} with {type(answer).__name__}, not a map")
        return answer

    def _receive(self, what: str) -> Any:
        try:
            frame = self._ws.recv(timeout=self.timeout)
        except TimeoutError:
            raise RemoteAgentError(f"the server at {self.url} did not answer {what} within {self.timeout:g} s "
                                   "(agent kwarg timeout=...)") from None
        except ConnectionClosed as e:
            raise self._gone(what, e) from None
        if isinstance(frame, str):  # openpi servers send the traceback as text, then close
            raise RemoteAgentError(f"the server at {self.url} failed on {what}:\n{frame}")
        try:
            return codec.unpackb(frame)
        except codec.CodecError as e:
            raise RemoteAgentError(f"the server at {self.url} sent a bad frame for {what}: {e}") from None

    def _gone(self, what: str, error: ConnectionClosed) -> RemoteAgentError:
        return RemoteAgentError(f"the server at {self.url} closed the connection during {what} ({error}); the chains "
                                "in flight are lost: restart the server and --resume the run")


def server_metadata(url: str, connect_timeout: float = DEFAULT_CONNECT_TIMEOUT) -> dict[str, Any]:
    """The metadata a policy server sends on connect."""
    conn = _Connection(url, connect_timeout, DEFAULT_TIMEOUT)
    conn.close()
    return conn.metadata


def _speaks_ours(metadata: dict[str, Any]) -> bool:
    return metadata.get("protocol") == PROTOCOL


# -- the agent ------------------------------------------------------------------------------------
class RemoteAgent:
    """The agent served at ``url`` (``ws://HOST:PORT``); see the module docstring."""

    obs_mode = DEFAULT_OBS_MODE  # the harness reads the server's through describe()
    batch_size = DEFAULT_BATCH_SIZE

    def __init__(self, url: str, timeout: float = DEFAULT_TIMEOUT, connect_timeout: float = DEFAULT_CONNECT_TIMEOUT,
                 adapter: str | None = None, action_horizon: int | None = None) -> None:
        if action_horizon is not None and (not isinstance(action_horizon, int) or action_horizon < 1):
            raise ValueError(f"action_horizon must be an integer >= 1, got {action_horizon!r}")
        self.url, self.timeout, self.connect_timeout = url, float(timeout), float(connect_timeout)
        self.action_horizon = action_horizon
        first = _Connection(url, self.connect_timeout, self.timeout)
        self.metadata = first.metadata
        self.ours = _speaks_ours(self.metadata)
        if self.ours and adapter is not None:
            raise ValueError(f"adapter={adapter!r}: the server at {url} is a susie_bench server, "
                             "which needs no adapter")
        self.adapter = None if self.ours else make_adapter(adapter)
        self.privileged = bool(self.metadata.get("privileged")) if self.ours else False
        # Ours: one connection for every slot. Others: one per slot (openpi's servers hold one chain).
        self._conns: dict[int, _Connection] = {0: first}
        self._epoch = 0  # bumped when the shared connection is re-opened
        self._slot_epoch: dict[int, int] = {}
        self._envs: dict[int, Any] = {}
        self._checked_envs: set[int] = set()
        self._instructions: dict[int, str] = {}
        self._chunks: dict[int, deque] = {}
        self._configured_batch: int | None = None

    @classmethod
    def describe(cls, url: str, connect_timeout: float = DEFAULT_CONNECT_TIMEOUT, adapter: str | None = None,
                 **_: Any) -> dict[str, Any]:
        """What the harness reads in place of class attributes: the served agent's ``obs_mode``,
        and (a susie_bench server) which agent it serves, with its checkpoints' digests, which
        ``results.json`` records and ``--resume`` requires unchanged."""
        metadata = server_metadata(url, connect_timeout)
        if not _speaks_ours(metadata):
            return {"obs_mode": make_adapter(adapter).obs_mode}
        return {"obs_mode": metadata.get("obs_mode", DEFAULT_OBS_MODE), "served": metadata.get("agent")}

    def close(self) -> None:
        for conn in self._conns.values():
            conn.close()

    # -- connections ----------------------------------------------------------------------------
    def _connection(self, slot: int) -> _Connection:
        key = 0 if self.ours else slot
        if key not in self._conns:
            self._conns[key] = _Connection(self.url, self.connect_timeout, self.timeout)
        return self._conns[key]

    def _chain_starts(self, slot: int) -> None:
        """A new chain in ``slot``: re-open a connection that has gone away (safe now for this slot)."""
        key = 0 if self.ours else slot
        conn = self._conns.get(key)
        if conn is not None and not conn.open:
            self._conns[key] = _Connection(self.url, self.connect_timeout, self.timeout)
            if self.ours:
                self._epoch += 1
                self._configured_batch = None
        self._slot_epoch[slot] = self._epoch
        self._chunks.pop(slot, None)
        if self.ours and self._configured_batch != self.batch_size:
            self._connection(slot).request(control("configure", batch_size=self.batch_size), "configure")
            self._configured_batch = self.batch_size

    def _check_slots(self, slots: Sequence[int]) -> None:
        stale = [s for s in slots if self._slot_epoch.get(s) != self._epoch]
        if stale:
            raise RemoteAgentError(f"the connection to {self.url} was re-opened while slots {stale} were mid-chain; "
                                   "their state on the server is lost: --resume the run")

    # -- the protocol ---------------------------------------------------------------------------
    def attach(self, env: Any, slot: int = 0) -> None:
        """Called by the harness when a chain starts in ``env``: checks that the server fits the
        env (first time per slot) and, for a privileged server, sends the env's state."""
        self._chain_starts(slot)
        if slot not in self._checked_envs:
            problems = env_mismatches(self.metadata, env) if self.ours else []
            if problems:
                raise RemoteAgentError(f"the policy served at {self.url} does not fit this env: " + "; ".join(problems))
            self._checked_envs.add(slot)
        if self.privileged:
            self._envs[slot] = env
            self._connection(slot).request(
                control("attach", slot=slot, env_id=env.spec.id, state=env.get_state()), "attach")

    def seed(self, seed: int, slot: int = 0) -> None:
        if self.ours:
            self._connection(slot).request(control("seed", slot=slot, seed=int(seed)), "seed")

    def reset(self, instruction: str, slot: int = 0) -> None:
        self._instructions[slot] = instruction
        self._chunks.pop(slot, None)
        if self.ours:
            answer = self._connection(slot).request(control("reset", slot=slot, instruction=instruction), "reset")
            if not answer.get("ok"):
                raise InstructionRefused(answer.get("refused", "refused by the server"))

    def act_batch(self, observations: Sequence[Observation], slots: Sequence[int]) -> np.ndarray:
        if not self.ours:
            return np.stack([self._act_openpi(obs, slot) for obs, slot in zip(observations, slots)])
        self._check_slots(slots)
        message = control("act_batch", slots=list(slots), observations=[dict(obs) for obs in observations])
        if self.privileged:
            message["states"] = [self._envs[slot].get_state() for slot in slots]
        actions = np.asarray(self._connection(slots[0]).request(message, "act_batch")["actions"])
        if actions.ndim != 3 or actions.shape[:2] != (len(slots), 1):
            raise RemoteAgentError(f"the server answered act_batch for {len(slots)} slots with actions of shape "
                                   f"{actions.shape}, expected ({len(slots)}, 1, D)")
        return actions[:, 0]

    def act(self, obs: Observation) -> np.ndarray:
        return self.act_batch([obs], [0])[0]

    def _act_openpi(self, obs: Observation, slot: int) -> np.ndarray:
        chunk = self._chunks.get(slot)
        if not chunk:
            frame = self.adapter.observation(obs, self._instructions[slot])
            actions = np.asarray(self.adapter.actions(self._connection(slot).request(frame, "an observation")))
            if actions.ndim == 1:
                actions = actions[None]
            if actions.ndim != 2 or len(actions) == 0:
                raise RemoteAgentError(f"the server's actions have shape {actions.shape}, expected (H, D)")
            chunk = self._chunks[slot] = deque(actions[: self.action_horizon or len(actions)])
        return chunk.popleft()
