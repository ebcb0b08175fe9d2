"""The policy family on bridge-like WidowX data: BridgeData's action convention, the WidowX
state and camera are chosen by the data, recorded in the model, and an agent acts only in an
env of its own family."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from susie_bench.agents.lcbc import LCBCAgent
from susie_bench.collection.bridge import BridgeConfig, collect
from susie_bench.data.calvin_dataset import DatasetError
from susie_bench.evaluation import evaluate_single_task
from susie_bench.evaluation.errors import RunConfigError
from susie_bench.evaluation.harness import EvalOptions
from susie_bench.envs.widowx.env import ACTION_HIGH, ACTION_LOW, ROBOT_OBS_SIZE
from susie_bench.models.diffusion_policy import DiffusionPolicy
from susie_bench.training import policy as trainer

from test_policy import train_args, write_dataset


@pytest.fixture(scope="module")
def bridge_data(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("bridge")
    collect(root, BridgeConfig(kind="robot", count=2, seed=3, image_size=48, max_steps=60), progress=False)
    return root


@pytest.fixture(scope="module")
def bridge_lcbc(bridge_data, tmp_path_factory) -> Path:
    return trainer.main(train_args(bridge_data, tmp_path_factory.mktemp("runs") / "lcbc", steps=3))


def test_bridge_data_selects_bridgedatas_actions_and_the_widowx_state(bridge_data, bridge_lcbc, tmp_path):
    policy = DiffusionPolicy.from_pretrained(bridge_lcbc)
    assert policy.config.action_convention == "bridge" and policy.config.state_dim == ROBOT_OBS_SIZE
    # the actions are standardised with the data's statistics, saved with the weights
    dataset = trainer.make_dataset(bridge_data, "training", trainer.KINDS["lcbc"], policy.config)
    mean, std = dataset.action_statistics()
    np.testing.assert_allclose(policy.action_mean.numpy(), mean, rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(policy.action_std.numpy(), np.maximum(std, 1e-6), rtol=1e-3, atol=1e-4)
    assert json.loads((bridge_lcbc / "config.json").read_text())["config"]["action_convention"] == "bridge"
    for kind in ("gcbc", "oracle-gcbc"):
        final = trainer.main(train_args(bridge_data, tmp_path / kind, kind=kind, steps=2))
        assert DiffusionPolicy.from_pretrained(final).config.action_convention == "bridge"


def test_a_bridge_policys_chunks_come_back_in_the_datas_units():
    from susie_bench.models.diffusion_policy import named_config

    for head in ("diffusion", "regression"):
        policy = DiffusionPolicy(named_config("tiny", "language", action_convention="bridge", action_head=head)).eval()
        policy.set_action_statistics(np.full(7, 0.5), np.full(7, 1e-3))
        batch = {"rgb_static": torch.zeros(2, 3, 32, 32, dtype=torch.uint8), "lang_emb": torch.zeros(2, 384)}
        chunks = policy.sample(batch)
        assert torch.all((chunks - 0.5).abs() < 0.01)  # standardised outputs within a few sigma of 0


def test_a_bridge_agent_runs_a_trial_and_refuses_calvin(bridge_lcbc, tmp_path):
    agent = LCBCAgent(checkpoint=bridge_lcbc)
    agent.reset("put the eggplant on the plate")
    action = agent.act({"rgb_static": np.zeros((256, 256, 3), np.uint8)})
    assert np.all(action >= ACTION_LOW) and np.all(action <= ACTION_HIGH) and action[6] in (0.0, 1.0)
    options = EvalOptions(agent_kwargs={"checkpoint": str(bridge_lcbc)}, out_dir=tmp_path / "A")
    result = evaluate_single_task("lcbc", "widowx-A", episodes=1, tasks=["eggplant_on_plate"], ep_len=3,
                                  options=options)
    assert result.results["complete"] and len(result.chains) == 1
    with pytest.raises(RunConfigError, match="'bridge'-convention actions.*takes 'calvin'"):
        evaluate_single_task("lcbc", "calvin-D", episodes=1, tasks=["open_drawer"], ep_len=3,
                             options=EvalOptions(agent_kwargs={"checkpoint": str(bridge_lcbc)}))


def test_a_calvin_policy_is_refused_by_the_widowx_scenes(tmp_path):
    calvin = trainer.main(train_args(write_dataset(tmp_path / "calvin"), tmp_path / "run", steps=2))
    with pytest.raises(RunConfigError, match="'calvin'-convention actions.*takes 'bridge'"):
        evaluate_single_task("lcbc", "widowx-A", episodes=1, tasks=["eggplant_on_plate"], ep_len=3,
                             options=EvalOptions(agent_kwargs={"checkpoint": str(calvin)}))


def test_moo_and_video_clips_are_refused_with_the_reason(bridge_data, tmp_path):
    with pytest.raises(trainer.TrainingError, match="moo trains on CALVIN data only"):
        trainer.main(train_args(bridge_data, tmp_path / "moo", kind="moo"))
    clips = tmp_path / "clips"
    collect(clips, BridgeConfig(kind="video", count=1, seed=1, image_size=32, max_steps=10), progress=False)
    with pytest.raises(DatasetError, match="video clips have no actions"):
        trainer.main(train_args(clips, tmp_path / "lcbc"))
