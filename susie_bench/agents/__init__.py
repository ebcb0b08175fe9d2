"""Agents for the benchmark; the protocol they follow is documented in :mod:`susie_bench.agents.base`."""

from susie_bench.agents.base import Agent, BatchAgent, InstructionRefused, Observation, check_agent
from susie_bench.agents.registry import available_agents, load_agent_class, make_agent

__all__ = [
    "Agent",
    "BatchAgent",
    "InstructionRefused",
    "Observation",
    "available_agents",
    "check_agent",
    "load_agent_class",
    "make_agent",
]
