"""Instructions for the CALVIN tasks: the bundled sentences, user files, and which task a
sentence asks for.

The bundled sentences were written for susie_bench (CALVIN's own are not reused): ten
training paraphrases per task and one held-out evaluation phrasing that no training
sentence matches. Their embeddings come from :mod:`susie_bench.text_encoder`.
"""

from __future__ import annotations

import difflib
import os
import re
import warnings
from functools import lru_cache
from typing import Any

from susie_bench import text_encoder
from susie_bench.tasks.calvin.tasks import TASKS
from susie_bench.tasks.instructions import instruction_sets


def instructions(which: str | os.PathLike = "eval") -> dict[str, list[str]]:
    """Sentences per task name: ``"eval"`` (one each), ``"train"`` (ten each), or the path of
    a JSON file ``{task_name: [sentence, ...]}`` covering any subset of the tasks."""
    return instruction_sets(TASKS, which)


def normalize(text: str) -> str:
    """Lower case, punctuation dropped, whitespace collapsed: how sentences are matched."""
    return " ".join(re.sub(r"[^\w\s]", " ", text.lower()).split())


@lru_cache(maxsize=1)
def _sentence_index() -> dict[str, str]:
    index = {}
    for task in TASKS:
        for sentence in (*task.instructions_train, task.instruction_eval):
            index[normalize(sentence)] = task.name
    return index


def task_from_instruction(text: str) -> str:
    """The task a bundled training or evaluation sentence asks for (matched after
    :func:`normalize`); ValueError naming the closest sentences if it is not one of them."""
    index = _sentence_index()
    key = normalize(text)
    if key in index:
        return index[key]
    close = difflib.get_close_matches(key, index, n=3, cutoff=0.5)
    raise ValueError(
        f"{text!r} is not a bundled CALVIN instruction; closest: "
        + (", ".join(f"{c!r} ({index[c]})" for c in close) or "none")
    )


def bundled_sentences() -> list[str]:
    """Every training and evaluation sentence the package ships, in task order."""
    return [s for task in TASKS for s in (*task.instructions_train, task.instruction_eval)]


def require_encoder() -> None:
    """ImportError now, rather than after hours of recording, if the bundled sentences could
    not be embedded (see :func:`susie_bench.text_encoder.require_encoder`)."""
    text_encoder.require_encoder(bundled_sentences())


_MOVED = ("EMBEDDING_DIM", "ENCODER_NAME", "CACHE_ENV_VAR", "cache_dir", "embed", "embed_tokens")


def __getattr__(name: str) -> Any:
    # The encoder moved to susie_bench.text_encoder; the old names work for one release.
    if name in _MOVED:
        warnings.warn(f"susie_bench.tasks.calvin.language.{name} moved to susie_bench.text_encoder.{name}",
                      DeprecationWarning, stacklevel=2)
        return getattr(text_encoder, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
