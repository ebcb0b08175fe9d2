"""The messages of a served policy, on top of openpi's protocol.

openpi's protocol (``openpi-client``'s ``WebsocketClientPolicy`` and openpi's
``websocket_policy_server.py``): binary websocket frames in :mod:`~susie_bench.wire.codec`; on
connect the server sends a metadata dict; then each client frame is an observation dict and
each answer is ``{"actions": (H, D) array, "server_timing": {...}}``; when handling a frame
fails, the server sends the traceback as a text frame and closes the connection (code 1011);
``GET /healthz`` answers ``OK``.

susie_bench adds control frames, dicts with the key :data:`CONTROL_KEY` naming their kind, so
that one connection can carry the harness's whole protocol for a worker's chain slots:

========== ====================================================== =====================
kind        fields                                                 answer
========== ====================================================== =====================
configure   ``batch_size``: the client's lockstep size             ``{"ok": True}``
seed        ``slot``, ``seed``                                     ``{"ok": True}``
attach      ``slot``, ``env_id``, ``state`` (privileged servers)   ``{"ok": True}``
reset       ``slot``, ``instruction``                              ``{"ok": True}``
act_batch   ``slots``, ``observations``, ``states`` (privileged)   ``{"actions": (N, H, D)}``
========== ====================================================== =====================

A plain (openpi) observation frame acts for slot 0 and carries the instruction under the
metadata's ``instruction_key``; a new instruction there resets slot 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from susie_bench.envs import is_widowx_env

PROTOCOL = "susie_bench/1"
CONTROL_KEY = "__susie_bench__"
CONTROL_KINDS = ("configure", "seed", "attach", "reset", "act_batch")
INSTRUCTION_KEY = "prompt"  # openpi's name for the instruction
HEALTH_PATH = "/healthz"

# What a client must know to turn an answer into env steps; the names are those of the env's docs
# (susie_bench.envs.calvin.env, susie_bench.envs.widowx.env).
ACTION_CONVENTIONS: dict[str, dict[str, Any]] = {
    "calvin-relative": {
        "names": ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"],
        "units": "position steps of 2 cm and euler-angle steps of 0.05 rad per unit, commanded-pose deltas "
                 "(CALVIN's relative actions); clipped to [-1, 1]",
        "gripper": "> 0 opens, <= 0 closes",
        "control_hz": 30,
    },
    "bridge-delta": {
        "names": ["dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper"],
        "units": "end-effector position change in metres and rotation change in radians, world axes "
                 "(BridgeData's convention); clipped to +-5 cm and +-0.25 rad",
        "gripper": "absolute command in [0, 1]: 1 open, 0 closed",
        "control_hz": 5,
    },
}


class ProtocolError(ValueError):
    """A frame that is valid msgpack but not a valid message."""


def action_convention(env_id: str) -> str:
    """The action convention of a registered env id."""
    return "bridge-delta" if is_widowx_env(env_id) else "calvin-relative"


def observation_spec(space: gym.spaces.Dict) -> dict[str, dict[str, Any]]:
    """``{key: {"shape": [...], "dtype": "uint8"}}`` of an env's observation space."""
    return {key: {"shape": list(sub.shape), "dtype": np.dtype(sub.dtype).name} for key, sub in space.spaces.items()}


def env_mismatches(metadata: Mapping[str, Any], env: gym.Env) -> list[str]:
    """What in a server's metadata does not fit ``env`` (empty: it fits)."""
    problems = []
    env_id = env.spec.id if env.spec is not None else None
    if env_id is not None and metadata.get("action", {}).get("convention") != action_convention(env_id):
        problems.append(f"the server's actions are {metadata.get('action', {}).get('convention')!r}, "
                        f"the env {env_id} takes {action_convention(env_id)!r}")
    ours = observation_spec(env.observation_space)
    for key, spec in metadata.get("observation", {}).items():
        if key not in ours:
            problems.append(f"the server needs observation {key!r}, which the env does not give "
                            f"(it gives {sorted(ours)})")
        elif ours[key] != spec:
            problems.append(f"observation {key!r}: the server expects {spec['dtype']} {tuple(spec['shape'])}, "
                            f"the env gives {ours[key]['dtype']} {tuple(ours[key]['shape'])}")
    return problems


def control(kind: str, **fields: Any) -> dict[str, Any]:
    """A control frame's dict."""
    if kind not in CONTROL_KINDS:
        raise ValueError(f"unknown control kind {kind!r}; expected one of {CONTROL_KINDS}")
    return {CONTROL_KEY: kind, **fields}
