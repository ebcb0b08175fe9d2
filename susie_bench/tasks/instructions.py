"""What every task suite shares about instructions: looking a task up by name, its instruction
sets (the bundled evaluation and training phrasings, or a user's JSON file), and the refusal
of an instruction by whoever is asked to follow it."""

from __future__ import annotations

import difflib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any


class InstructionRefused(Exception):
    """Raised by an agent's ``reset`` when it cannot do the instruction from the current state;
    the harness scores the instruction as failed and records the message. (Part of the agent
    protocol, :mod:`susie_bench.agents.base`; defined here so that the scripted experts, which
    sit below the agents, raise it too.)"""


def lookup_task(tasks_by_name: Mapping[str, Any], name: str, suite: str) -> Any:
    """``tasks_by_name[name]``; ValueError with the closest names if there is none."""
    try:
        return tasks_by_name[name]
    except KeyError:
        close = difflib.get_close_matches(str(name), list(tasks_by_name), n=3)
        raise ValueError(f"unknown {suite} task {name!r}; did you mean one of {close}?") from None


def instruction_sets(tasks: Sequence[Any], which: str | os.PathLike) -> dict[str, list[str]]:
    """Sentences per task name: ``"eval"`` (each task's ``instruction_eval``), ``"train"`` (its
    ``instructions_train``), or the path of a JSON file ``{task_name: [sentence, ...]}``
    covering any subset of ``tasks``."""
    if which == "eval":
        return {task.name: [task.instruction_eval] for task in tasks}
    if which == "train":
        return {task.name: list(task.instructions_train) for task in tasks}
    path = Path(which)
    if not path.is_file():
        raise ValueError(f"instructions: expected 'eval', 'train' or a JSON file, got {str(which)!r}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise ValueError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object {{task_name: [sentences]}}")
    names = [task.name for task in tasks]
    unknown = sorted(name for name in data if name not in names)
    if unknown:
        hints = {name: difflib.get_close_matches(name, names, n=1) for name in unknown}
        raise ValueError(f"{path}: unknown task names {unknown} (closest: {hints})")
    bad = sorted(name for name, sentences in data.items()
                 if not isinstance(sentences, list) or not sentences
                 or not all(isinstance(s, str) and s.strip() for s in sentences))
    if bad:
        raise ValueError(f"{path}: tasks {bad} need a non-empty list of non-empty sentences")
    return {name: list(sentences) for name, sentences in data.items()}
