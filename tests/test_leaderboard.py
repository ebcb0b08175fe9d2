"""The published runs in ``leaderboard/``: complete, made from a clean tree, and their numbers
exactly what their own chain records give (so no entry is partial or edited by hand)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from susie_bench.evaluation.metrics import summarize, summarize_single_task
from susie_bench.evaluation.rundir import CHAINS_FILE, RESULTS_FILE
from susie_bench.tables import read_results

LEADERBOARD = Path(__file__).resolve().parents[1] / "leaderboard"
ENTRIES = sorted(path.parent for path in LEADERBOARD.glob(f"*/{RESULTS_FILE}"))


def test_there_are_entries():
    assert len(ENTRIES) >= 10


@pytest.mark.parametrize("entry", ENTRIES, ids=[entry.name for entry in ENTRIES])
def test_entry_is_complete_clean_and_matches_its_chains(entry):
    _, results = read_results(entry)
    assert results["complete"]
    assert results["git_dirty"] is False and len(results["git_revision"]) == 40
    assert results["command"].startswith("susie-bench run ")  # the command that made it, to repeat
    records = [json.loads(line) for line in (entry / CHAINS_FILE).read_text().splitlines()]
    if results.get("protocol", "chains") == "chains":
        assert len(records) == results["num_chains"]
        summary = summarize(records)
    else:
        assert len(records) == results["num_episodes"]
        summary = summarize_single_task(records, results["tasks"])
    assert summary == {key: results[key] for key in summary}


@pytest.mark.parametrize("entry", [e for e in ENTRIES if read_results(e)[1].get("protocol", "chains") == "chains"],
                         ids=lambda e: e.name)
def test_a_chained_entrys_row_brackets_its_average_length(entry):
    from susie_bench.tables import results_row

    row = results_row(entry)
    low, high = row.avg_len_interval
    assert low <= row.avg_len <= high and high - low < 1.0  # 100 chains or more
