"""CALVIN's long-horizon metrics, and the single-task protocol's, from chain records.

A chain record (one line of ``chains.jsonl``) lists the subtasks it attempted, in order, each
``{"task", "instruction", "success", "steps"}``; the chain stopped at its first failure, so
``num_successes`` is the length of its run of successes. A single-task episode is a chain of
one task, so its ``num_successes`` is 1 (success) or 0.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

CHAIN_LENGTH = 5
# Records that count towards the metrics. An agent error is not a failed instruction: such a
# chain is redone on resume and never enters the numbers.
SCORED_STATUSES = ("ok", "physics_error")


def summarize(records: Iterable[Mapping[str, Any]], chain_length: int = CHAIN_LENGTH) -> dict[str, Any]:
    """``avg_seq_len``, ``chain_sr`` ("1".."5": share of chains with at least i successes in a
    row) and ``task_info`` (task -> {"success", "total"}), CALVIN's ``results.json`` keys.

    Rates are ``None`` when there are no chains yet (a run that has just started).
    """
    scored = [r for r in records if r["status"] in SCORED_STATUSES]
    lengths = [int(r["num_successes"]) for r in scored]
    n = len(lengths)
    chain_sr = {
        str(i): (sum(length >= i for length in lengths) / n if n else None)
        for i in range(1, chain_length + 1)
    }
    task_info: dict[str, dict[str, int]] = {}
    for record in scored:
        for subtask in record["subtasks"]:
            counts = task_info.setdefault(subtask["task"], {"success": 0, "total": 0})
            counts["total"] += 1
            counts["success"] += int(bool(subtask["success"]))
    return {
        "avg_seq_len": sum(lengths) / n if n else None,
        "chain_sr": chain_sr,
        "task_info": dict(sorted(task_info.items())),
        "num_chains_scored": n,
        "num_physics_errors": sum(r["status"] == "physics_error" for r in scored),
        "num_refused": sum("refused" in s for r in scored for s in r["subtasks"]),
    }


def wilson_interval(successes: int, trials: int, level: float = 0.95) -> tuple[float, float] | None:
    """The Wilson score interval of a success rate (None without trials): unlike the normal
    approximation it stays inside [0, 1] and is not empty at 0 or 10 successes in 10."""
    from statistics import NormalDist

    if trials <= 0:
        return None
    z = NormalDist().inv_cdf(0.5 + level / 2)
    p, n = successes / trials, trials
    centre, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, (centre - half) / (1 + z * z / n)), min(1.0, (centre + half) / (1 + z * z / n)))


def intervals(records: Iterable[Mapping[str, Any]], chain_length: int = CHAIN_LENGTH, level: float = 0.95,
              resamples: int = 10_000, seed: int = 0) -> dict[str, Any]:
    """Confidence intervals of :func:`summarize`'s numbers over the scored chains: Wilson score
    intervals of each ``chain_sr`` rate and a seeded percentile bootstrap of ``avg_seq_len``
    (chains resampled with replacement), as ``(low, high)`` pairs; None before any chain."""
    import numpy as np

    lengths = np.array([int(r["num_successes"]) for r in records if r["status"] in SCORED_STATUSES])
    n = len(lengths)
    if not n:
        return {"level": level, "avg_seq_len": None, "chain_sr": {str(i): None for i in range(1, chain_length + 1)}}
    means = lengths[np.random.default_rng(seed).integers(0, n, (resamples, n))].mean(axis=1)
    low, high = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return {"level": level, "avg_seq_len": (float(low), float(high)),
            "chain_sr": {str(i): wilson_interval(int((lengths >= i).sum()), n, level)
                         for i in range(1, chain_length + 1)}}


def format_rates(chain_sr: Mapping[str, float | None]) -> str:
    """``"1/5 0.80 | 2/5 0.50 | ..."``: the progress-bar postfix."""
    n = len(chain_sr)
    return " | ".join(
        f"{i}/{n} " + ("-" if rate is None else f"{rate:.2f}") for i, rate in
        ((int(k), v) for k, v in chain_sr.items())
    )


def summarize_single_task(records: Iterable[Mapping[str, Any]], tasks: Sequence[str]) -> dict[str, Any]:
    """Per-task success of single-task episodes (chain records with one task each), in the order of
    ``tasks``: ``success_rates`` (task -> share of its episodes that succeeded), ``task_info``
    (task -> {"success", "total"}) and ``average_success_rate``, the mean of the per-task rates
    (Table 3's "average"; ``None`` until every task has an episode, so that a partial run's
    average does not silently leave a task out).
    """
    scored = [r for r in records if r["status"] in SCORED_STATUSES]
    task_info = {task: {"success": 0, "total": 0} for task in tasks}
    for record in scored:
        counts = task_info[record["tasks"][0]]
        counts["total"] += 1
        counts["success"] += int(record["num_successes"] > 0)
    rates = {task: (c["success"] / c["total"] if c["total"] else None) for task, c in task_info.items()}
    have_all = all(rate is not None for rate in rates.values())
    return {
        "success_rates": rates,
        "average_success_rate": sum(rates.values()) / len(rates) if have_all and rates else None,
        "task_info": task_info,
        "num_episodes_scored": len(scored),
        "num_physics_errors": sum(r["status"] == "physics_error" for r in scored),
        "num_refused": sum("refused" in s for r in scored for s in r["subtasks"]),
    }


def format_task_rates(success_rates: Mapping[str, float | None]) -> str:
    """``"open_drawer 0.80 | turn_on_led -"``: the single-task progress-bar postfix."""
    return " | ".join(f"{task} " + ("-" if rate is None else f"{rate:.2f}") for task, rate in success_rates.items())
