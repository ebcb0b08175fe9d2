"""The CALVIN benchmark's tasks, instructions and long-horizon evaluation chains.

- :data:`TASKS` (CALVIN's order) and :data:`TASKS_BY_NAME`: each :class:`Task` has its
  category, symbolic rules, success test ``task.success(start_info, info)`` and sentences.
- :func:`applicable` / :func:`apply`: the symbolic rules, for planning and chain checking.
- :func:`eval_sequences`: CALVIN's evaluation chains, exactly as CALVIN samples them;
  :func:`initial_obs` turns a chain's symbolic start into an ``env.reset`` state.
- :func:`instructions`, :func:`task_from_instruction`: language (embeddings:
  :mod:`susie_bench.text_encoder`).

Importing this module does not import torch.
"""

import warnings as _warnings
from typing import Any as _Any

from susie_bench import text_encoder as _text_encoder

from susie_bench.tasks.calvin.chains import eval_sequences, initial_states, is_valid_chain
from susie_bench.tasks.calvin.language import instructions, normalize, task_from_instruction
from susie_bench.tasks.calvin.start import initial_obs, neutral_robot_obs, scene_layout
from susie_bench.tasks.calvin.symbolic import STATE_VALUES, Rule, SymbolicState, check_state
from susie_bench.tasks.calvin.tasks import (
    TASK_NAMES,
    TASKS,
    TASKS_BY_NAME,
    Task,
    applicable,
    apply,
    get_task,
)

__all__ = [
    "STATE_VALUES", "TASKS", "TASKS_BY_NAME", "TASK_NAMES", "Rule",
    "SymbolicState", "Task", "applicable", "apply", "check_state", "eval_sequences",
    "get_task", "initial_obs", "initial_states", "instructions", "is_valid_chain",
    "neutral_robot_obs", "normalize", "scene_layout", "task_from_instruction",
]


def __getattr__(name: str) -> _Any:
    # embed and EMBEDDING_DIM moved to susie_bench.text_encoder; the old names work for one release.
    if name in ("embed", "EMBEDDING_DIM"):
        _warnings.warn(f"susie_bench.tasks.calvin.{name} moved to susie_bench.text_encoder.{name}",
                       DeprecationWarning, stacklevel=2)
        return getattr(_text_encoder, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
