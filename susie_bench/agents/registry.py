"""Finding agents by name: built-ins, the ``susie_bench.agents`` entry-point group, ``module:Class``."""

from __future__ import annotations

import importlib
import warnings
from importlib.metadata import entry_points
from typing import Any

from susie_bench.agents.base import check_agent

ENTRY_POINT_GROUP = "susie_bench.agents"
# The package's own agents, also declared as entry points in pyproject.toml. Listed here too so
# that a source checkout that was never pip-installed (no entry-point metadata) still finds them.
BUILTIN_AGENTS: dict[str, str] = {
    "random": "susie_bench.agents.random_agent:RandomAgent",
    "scripted": "susie_bench.experts.calvin:ScriptedAgent",
    "lcbc": "susie_bench.agents.lcbc:LCBCAgent",
    "oracle-gcbc": "susie_bench.agents.oracle_gcbc:OracleGCBCAgent",
    "moo": "susie_bench.agents.moo:MOOAgent",
    "susie": "susie_bench.agents.susie:SusieAgent",
    "unipi": "susie_bench.agents.unipi:UniPiAgent",
    "remote": "susie_bench.agents.remote:RemoteAgent",
    "lerobot": "susie_bench.agents.lerobot_policy:LeRobotPolicyAgent",
    "feature-lcbc": "susie_bench.agents.feature_policy:FeatureLCBCAgent",
    "feature-oracle-gcbc": "susie_bench.agents.feature_policy:FeatureOracleGCBCAgent",
    "feature-susie": "susie_bench.agents.feature_policy:FeatureSusieAgent",
}


def available_agents() -> dict[str, str]:
    """Agent name -> ``"module:Class"`` target, from the built-ins and installed entry points."""
    agents = dict(BUILTIN_AGENTS)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in agents and agents[ep.name] != ep.value:
            # An install whose metadata predates a move names an agent by its old path, which
            # still imports (with a warning) the same class: keep the first path.
            if _same_object(ep.value, agents[ep.name]):
                continue
            raise RuntimeError(
                f"two agents are registered as {ep.name!r}: {agents[ep.name]} and {ep.value}"
            )
        agents[ep.name] = ep.value
    return agents


def _same_object(target: str, other: str) -> bool:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            return load_object(target) is load_object(other)
        except (ImportError, AttributeError, ValueError):
            return False


def load_object(target: str) -> Any:
    """Import ``"package.module:attribute"`` (the attribute may be dotted)."""
    module_name, sep, attribute = target.partition(":")
    if not sep or not module_name or not attribute:
        raise ValueError(f"expected 'module:attribute', got {target!r}")
    try:
        obj: Any = importlib.import_module(module_name)
    except ModuleNotFoundError as e:
        if e.name is None or not (module_name == e.name or module_name.startswith(e.name + ".")):
            raise  # the module exists, but something it imports is missing: say so as is
        raise ImportError(f"cannot import {target!r}: no module named {e.name!r}") from None
    for part in attribute.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ImportError(f"module {module_name!r} has no attribute {attribute!r}") from None
    return obj


def agent_target(name: str) -> str:
    """A registered name or a ``module:Class`` path -> the ``module:Class`` to import."""
    if ":" in name:
        return name
    agents = available_agents()
    if name not in agents:
        raise ValueError(
            f"unknown agent {name!r}; registered agents: {sorted(agents)} "
            "(or pass an importable 'module:Class')"
        )
    return agents[name]


def load_agent_class(name: str) -> type:
    cls = load_object(agent_target(name))
    if not callable(cls):
        raise TypeError(f"agent {name!r} resolves to {cls!r}, which is not a class or factory")
    return cls


def make_agent(name: str, **kwargs: Any) -> Any:
    """Construct the agent registered as ``name`` (or at ``module:Class``) with ``kwargs``."""
    agent = load_agent_class(name)(**kwargs)
    check_agent(agent)
    return agent
