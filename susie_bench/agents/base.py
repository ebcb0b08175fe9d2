"""The agent protocol: what ``susie_bench.evaluation`` needs from a policy.

An agent is any object with two methods::

    class MyAgent:
        def reset(self, instruction: str) -> None:
            '''A new instruction starts (the env is *not* reset between a chain's instructions).'''

        def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
            '''One observation in, one 7-d action in [-1, 1] out.'''

``obs`` is the env's observation dict (``rgb_static`` (200, 200, 3) uint8, ``rgb_gripper``
(84, 84, 3) uint8, ``robot_obs`` (15,), ``scene_obs`` (24,); see :mod:`susie_bench.envs`), and
the action is CALVIN's relative action ``(dx, dy, dz, droll, dpitch, dyaw, gripper)`` whose
gripper component opens when > 0. The env clips; the harness only checks the shape and that the
values are finite, and reports anything else as an agent error.

Optional members, used when present (``obs_mode`` and ``batch_size`` are read from the class
when the agent is given by name, so declare them as class attributes):

``obs_mode: str``
    ``"rgb"`` (default), ``"rgbd"`` or ``"state"``; the harness makes the env with it, so an
    agent that needs no images (the random agent) skips rendering entirely.

``action_convention: str``
    ``"calvin"`` (CALVIN's relative actions, gripper -1/+1) or ``"bridge"`` (BridgeData's
    metres and radians per step, gripper 0/1): the actions the agent gives. The harness refuses
    to run it in an env that takes the other kind (the learned agents report their policy's,
    through ``describe``); without it the agent is trusted.

``seed(seed: int) -> None``
    Called at the start of every chain, before its first ``reset``, with a seed derived from
    ``(run seed, chain index)`` only (single-task runs: ``(run seed, task, episode)``). Draw all
    of the agent's randomness from it and a run gives the same numbers with any number of
    workers, after a resume, and in lockstep.

``attach(env) -> None`` (privileged agents only)
    Called with the *unwrapped* env every time a chain (re)starts in it, after the env's reset
    and before ``seed`` and the first ``reset``; a batching agent's ``attach`` takes the
    ``slot`` keyword too. Scripted experts and oracles use it to plan from the simulator's
    state (``env.layout``, ``env.current_info()``); a policy under evaluation must not.

``act_batch(observations, slots) -> np.ndarray`` (shape ``(len(observations), 7)``)
    For agents that batch (one forward pass of a network for many chains). The harness then
    steps up to ``batch_size`` chains in lockstep in one process (attribute ``batch_size``,
    default 8; ``evaluate(batch_size=...)`` overrides). Each chain occupies a *slot*
    ``0 <= slot < batch_size`` for its whole run, and the agent keeps its per-chain state
    (instruction, subgoal, action buffers) per slot: a batching agent's ``reset`` and ``seed``
    take a ``slot`` keyword (``reset(instruction, slot=0)``, ``seed(seed, slot=0)``), and
    ``act_batch`` gets the slot of every observation, since chains end at different times and
    the batch shrinks at the end of a run. The harness then never calls ``act``. Before the
    first chain it sets the instance's ``batch_size`` to the run's lockstep size. A network
    call's float rounding depends on its row count, so an agent whose per-chain results must
    not depend on the worker count, the backend or a resume computes on a fixed number of rows
    (the policy agents pad to ``batch_size``) or one chain at a time (SuSIE's subgoals).

``new_subgoal(slot=0) -> np.ndarray | None`` (agents that plan with generated subgoal images)
    The subgoal image (uint8 ``(H, W, 3)``) the agent made for ``slot`` during its latest
    ``act`` / ``act_batch`` call, or None if that call made none. Read by the harness after
    every step of the chains that ``susie-bench run --subgoals K`` draws (``slot`` only for
    batching agents); the harness, not the agent, writes the pictures.

``new_plan(slot=0) -> np.ndarray | None`` (agents that plan with generated videos)
    The clip (uint8 ``(T, H, W, 3)``) the agent generated for ``slot`` during its latest
    ``act`` / ``act_batch`` call, or None; read like ``new_subgoal`` for the chains that
    ``susie-bench run --plans K`` films (each clip beside the real frames of its steps).

``model_dirs(**kwargs) -> dict[str, Path]`` (classmethod) and ``checkpoints: dict[str, str]``
    For agents that load trained models: the model directories, by option, that the agent made
    with these constructor arguments loads (the classmethod, for an agent given by name), or
    that this instance loaded (the attribute, for an instance). ``results.json`` records each
    one's path and the digest of its configs and weights under ``agent_checkpoints``, and
    ``--resume`` refuses a run whose weights changed.

``describe(**kwargs) -> dict[str, Any]`` (classmethod)
    For agents whose optional attributes depend on their arguments: the values (``obs_mode``)
    that an instance built with these arguments has. The harness reads them in place of the
    class attributes (the remote agent asks its server which observations it needs) and records
    the whole dict in ``results.json`` under ``agent.described``, part of what ``--resume`` checks.

Plugging in your own agent: ``susie-bench run --agent my_pkg.my_module:MyAgent`` (any importable
``module:Class``), with constructor arguments as ``--agent-kwarg key=value`` pairs, or register a
name in your package's ``pyproject.toml``::

    [project.entry-points."susie_bench.agents"]
    my_agent = "my_pkg.my_module:MyAgent"

An agent that cannot do what an instruction asks from the state it finds (a scripted expert
whose task precondition does not hold, because an earlier subtask succeeded but left the world
off-plan) raises :class:`InstructionRefused` from ``reset``: the instruction counts as failed
(the chain ends there, as after any failure) and its subtask record gives the reason under
``"refused"``. Any other exception raised by an agent method ends the run with an
``agent_error`` record naming the chain and instruction; it is never counted as a failed
instruction.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from susie_bench.envs.calvin.env import OBS_MODES
from susie_bench.tasks.instructions import InstructionRefused

__all__ = ["Agent", "BatchAgent", "InstructionRefused", "Observation", "agent_obs_mode", "check_agent",
           "is_batch_agent", "DEFAULT_OBS_MODE", "DEFAULT_BATCH_SIZE"]

Observation = dict[str, np.ndarray]
DEFAULT_OBS_MODE = "rgb"
DEFAULT_BATCH_SIZE = 8


@runtime_checkable
class Agent(Protocol):
    """The required part of the protocol (see the module docstring for the optional members)."""

    def reset(self, instruction: str) -> None: ...

    def act(self, obs: Observation) -> np.ndarray: ...


@runtime_checkable
class BatchAgent(Protocol):
    """An agent that steps several chains at once; each chain is identified by its slot."""

    def reset(self, instruction: str, slot: int = 0) -> None: ...

    def act_batch(self, observations: Sequence[Observation], slots: Sequence[int]) -> np.ndarray: ...


def is_batch_agent(agent: object) -> bool:
    return callable(getattr(agent, "act_batch", None))


def agent_obs_mode(agent: object) -> str:
    """The observation mode the agent (or agent class) asks for, validated."""
    obs_mode = getattr(agent, "obs_mode", DEFAULT_OBS_MODE)
    if obs_mode not in OBS_MODES:
        name = agent.__name__ if isinstance(agent, type) else type(agent).__name__
        raise ValueError(f"agent {name} has obs_mode {obs_mode!r}; expected one of {OBS_MODES}")
    return obs_mode


def check_agent(agent: object) -> None:
    """Raise a TypeError naming what is missing if ``agent`` does not follow the protocol."""
    name = type(agent).__name__
    if not callable(getattr(agent, "reset", None)):
        raise TypeError(f"agent {name} has no reset(instruction) method")
    if not (callable(getattr(agent, "act", None)) or is_batch_agent(agent)):
        raise TypeError(f"agent {name} has neither act(obs) nor act_batch(observations, slots)")
    agent_obs_mode(agent)
