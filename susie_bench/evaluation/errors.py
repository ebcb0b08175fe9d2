"""Why an evaluation stopped."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


class EvaluationError(Exception):
    """Base class: the run did not finish, for the reason in the message."""


class RunConfigError(EvaluationError, ValueError):
    """Bad settings: unknown agent/env/instruction set, bad numbers, unusable output directory."""


class WorkerError(EvaluationError, RuntimeError):
    """A worker process failed outside the agent (an env or harness error), or was killed."""


class AgentBuildError(EvaluationError):
    """The agent could not be built from its name and kwargs (an unreadable checkpoint, say)."""


class AgentError(EvaluationError):
    """The agent raised (or returned an unusable action); the run stopped and is incomplete.

    ``record`` is the chain's ``agent_error`` record, as written to ``chains.jsonl``.
    """

    def __init__(self, agent: str, record: Mapping[str, Any]) -> None:
        self.record = dict(record)
        error = record["error"]
        if "episode" in record:  # a single-task episode: one instruction
            where = f"episode {record['episode']} of {record['tasks'][0]}"
        else:
            where = f"chain {record['chain']}, instruction {error['subtask'] + 1}/{len(record['tasks'])}"
        task = f"{error['task']}: {error['instruction']!r}" if error["instruction"] else error["task"]
        super().__init__(
            f"agent {agent} failed in {where} ({task}), step {error['step']}, in {error['where']}(): "
            f"{error['message']}\n{error['traceback']}".rstrip()
        )
