"""The package's layers hold (import-linter's contracts in .importlinter), and the module paths
that moved still import, with a warning, for one release."""

from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

MOVED = {
    "susie_bench.agents.scripted": "susie_bench.experts.calvin.expert",
    "susie_bench.agents.widowx_expert": "susie_bench.experts.widowx.expert",
    "susie_bench.tasks.calvin.oracle": "susie_bench.experts.calvin.oracle",
    "susie_bench.data.collect": "susie_bench.collection.calvin",
    "susie_bench.data.bridge_collect": "susie_bench.collection.bridge",
    "susie_bench.data.layout": "susie_bench.data.calvin_format",
    "susie_bench.envs.calvin.layout": "susie_bench.envs.calvin.geometry",
    "susie_bench.envs.widowx.scenes": "susie_bench.envs.widowx.scene",
    "susie_bench.envs.widowx.training": "susie_bench.envs.widowx.training_scenes",
    "susie_bench.tasks.bridge": "susie_bench.tasks.widowx.bridge",
    "susie_bench.evaluation.chains": "susie_bench.evaluation.chain_runner",
}


def test_import_contracts_are_kept():
    lint = shutil.which("lint-imports")
    if lint is None:
        pytest.skip("import-linter is not installed (pip install 'susie_bench[test]')")
    done = subprocess.run([lint], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "0 broken" in done.stdout


@pytest.mark.parametrize("old, new", sorted(MOVED.items()))
def test_a_moved_module_still_imports_from_its_old_path_with_a_warning(old, new):
    # A fresh interpreter: the old name must not be imported already.
    code = (f"import warnings, sys; warnings.simplefilter('error', DeprecationWarning)\n"
            f"try:\n    import {old}\nexcept DeprecationWarning as w:\n    print('warned', w)\n"
            f"warnings.simplefilter('ignore')\nimport {old}, {new}\n"
            f"print(sys.modules[{old!r}] is sys.modules[{new!r}])")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"warned {old} moved to {new}" in done.stdout
    assert done.stdout.strip().endswith("True")


def test_moved_names_of_the_instruction_modules_warn_and_resolve():
    from susie_bench import text_encoder
    from susie_bench.tasks import calvin
    from susie_bench.tasks.calvin import language

    with pytest.warns(DeprecationWarning, match="susie_bench.text_encoder.embed"):
        assert calvin.embed is text_encoder.embed
    with pytest.warns(DeprecationWarning, match="susie_bench.text_encoder.embed_tokens"):
        assert language.embed_tokens is text_encoder.embed_tokens
    with pytest.raises(AttributeError):
        language.no_such_name  # noqa: B018


def test_the_scripted_entry_point_is_the_new_module():
    from susie_bench.agents.registry import load_agent_class
    from susie_bench.experts.calvin import ScriptedAgent

    assert load_agent_class("scripted") is ScriptedAgent
    assert importlib.import_module(ScriptedAgent.__module__).__name__ == "susie_bench.experts.calvin.expert"


def test_an_entry_point_under_a_moved_path_is_the_same_agent(monkeypatch):
    from importlib.metadata import EntryPoint

    from susie_bench.agents import registry

    stale = [EntryPoint("scripted", "susie_bench.agents.scripted:ScriptedAgent", registry.ENTRY_POINT_GROUP)]
    monkeypatch.setattr(registry, "entry_points", lambda group: stale)
    assert registry.available_agents()["scripted"] == registry.BUILTIN_AGENTS["scripted"]
    other = [EntryPoint("scripted", "susie_bench.agents.random_agent:RandomAgent", registry.ENTRY_POINT_GROUP)]
    monkeypatch.setattr(registry, "entry_points", lambda group: other)
    with pytest.raises(RuntimeError, match="two agents are registered as 'scripted'"):
        registry.available_agents()
