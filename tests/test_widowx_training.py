"""Training on WidowX data: the policy family on bridge-like data (BridgeData's action
convention, the WidowX state and camera chosen by the data, recorded in the model, and an agent
that acts only in an env of its own family), and SuSIE's subgoal model on robot data alone or
co-trained with video clips (the paper's Table 4)."""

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
def clips(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("clips")
    collect(root, BridgeConfig(kind="video", count=2, seed=1, image_size=32, max_steps=30), progress=False)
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
    np.testing.assert_allclose(policy.action_statistics.mean.numpy(), mean, rtol=1e-3, atol=1e-4)
    np.testing.assert_allclose(policy.action_statistics.std.numpy(), np.maximum(std, 1e-6), rtol=1e-3, atol=1e-4)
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


def test_video_clips_are_refused_with_the_reason(clips, tmp_path):
    with pytest.raises(DatasetError, match="video clips have no actions"):
        trainer.main(train_args(clips, tmp_path / "lcbc"))


# -- MOO ---------------------------------------------------------------------------------------------
def test_trajectory_boxes_are_each_trajectorys_first_frame_objects(bridge_data):
    from susie_bench.data.calvin_dataset import CalvinDataset
    from susie_bench.data.widowx_boxes import build_trajectory_boxes, trajectory_boxes_path
    from susie_bench.envs.widowx.env import WidowXEnv
    from susie_bench.envs.widowx.segmentation import ObjectLocator

    ds = CalvinDataset(bridge_data, "training")
    boxes = build_trajectory_boxes(ds, progress=False)
    assert len(boxes) == len(ds.annotations) == 2 and boxes.disagreements == 0
    mtime = trajectory_boxes_path(ds.dir, 48).stat().st_mtime_ns
    assert build_trajectory_boxes(ds, progress=False).fingerprint == boxes.fingerprint  # reused, not rebuilt
    assert trajectory_boxes_path(ds.dir, 48).stat().st_mtime_ns == mtime
    for a, ann in enumerate(ds.annotations):
        record = ds.manifest["trajectories"][f"{a:07d}"]
        family, thing, other = record["task"].split(":")
        entities = boxes.entities(a)
        assert entities.object == thing and entities.target == (None if family == "move" else other)
        assert "the object of interest" in entities.masked_instruction
        # the boxes are where the object is in the recorded first frame: its pixels differ from
        # the same frame rendered without the object's geoms
        object_box, _ = boxes.boxes(ann.start, a)
        assert object_box is not None and boxes.boxes(ann.end, a) == boxes.boxes(ann.start, a)
        env = WidowXEnv(record["scene"], image_size=48)
        obs, _ = env.reset(options={"layout": record["layout"]})
        np.testing.assert_array_equal(obs["rgb_static"], ds.frame(ann.start, keys=("rgb_static",))["rgb_static"])
        locator = ObjectLocator(env.model, 48)
        assert locator.boxes(env, [thing])[thing] == object_box
        locator.close()
        env.close()


def test_moo_trains_on_bridge_data_and_runs_a_widowx_trial(bridge_data, tmp_path):
    from susie_bench.data.moo import MooTrainingDataset

    final = trainer.main(train_args(bridge_data, tmp_path / "moo", kind="moo", steps=2))
    policy = DiffusionPolicy.from_pretrained(final)
    assert policy.config.action_convention == "bridge" and policy.config.conditioning == "language_mask"
    dataset = trainer.make_dataset(bridge_data, "training", trainer.KINDS["moo"], policy.config)
    assert isinstance(dataset, MooTrainingDataset)
    sample = dataset[(0, 0)]
    assert sample["mask"].shape == (1, policy.config.image_size, policy.config.image_size)
    for detector in ("ground-truth", "perturbed"):
        options = EvalOptions(agent_kwargs={"checkpoint": str(final), "detector": detector},
                              out_dir=tmp_path / f"A-{detector}")
        result = evaluate_single_task("moo", "widowx-A", episodes=1, tasks=["eggplant_in_pot"], ep_len=3,
                                      options=options)
        assert result.results["complete"] and result.results["num_refused"] == 0


def test_the_moo_agent_masks_the_instructions_objects_in_a_widowx_scene(bridge_data, tmp_path):
    from susie_bench.agents.moo import MOOAgent
    from susie_bench.envs.boxes import box_centre
    from susie_bench.envs.widowx.env import WidowXEnv
    from susie_bench.envs.widowx.segmentation import ObjectLocator

    final = trainer.main(train_args(bridge_data, tmp_path / "moo", kind="moo", steps=1))
    agent = MOOAgent(checkpoint=final)
    env = WidowXEnv("A")
    env.reset(seed=0)
    agent.attach(env)
    agent.reset("put the eggplant in the pot")
    mask = agent._slot(0)["mask"][0].numpy()
    truth = ObjectLocator(env.model, 256).boxes(env, ["eggplant", "pot"])
    scale = mask.shape[0] / 256  # the policy's image side over the camera's
    for name, value in (("eggplant", 1.0), ("pot", 0.5)):
        rows, cols = np.nonzero(mask == value)
        cx, cy = box_centre(truth[name])
        assert abs(cols.mean() + 0.5 - cx * scale) <= 1 and abs(rows.mean() + 0.5 - cy * scale) <= 1
    env.close()


# -- the subgoal model ------------------------------------------------------------------------------
def subgoal_args(data: Path, out: Path, **overrides):
    from susie_bench.training import subgoal

    settings = dict(data=str(data), out=str(out), config="tiny", steps=3, batch_size=4, num_workers=0,
                    checkpoint_minutes=0.0, log_every=1, val_batches=1, progress=False, samples=False,
                    command=["test"])
    return subgoal.TrainArgs(**{**settings, **overrides})


def test_the_subgoal_model_trains_on_robot_data_alone_and_with_clips(bridge_data, clips, tmp_path):
    from susie_bench.training import subgoal

    robot = subgoal.main(subgoal_args(bridge_data, tmp_path / "robot"))
    run = json.loads((tmp_path / "robot" / "run.json").read_text())["args"]
    assert (run["k_min"], run["k_max"]) == (11, 14) and "clips" not in run  # SuSIE's Bridge k
    both = subgoal.main(subgoal_args(bridge_data, tmp_path / "both", clips=str(clips)))
    run = json.loads((tmp_path / "both" / "run.json").read_text())["args"]
    assert run["clips"] == str(clips.resolve()) and run["clip_share"] == 0.6
    meta = json.loads((both / "meta.json").read_text())
    assert len(meta["clips_fingerprint"]) == 64 and meta["clips_fingerprint"] != meta["data_fingerprint"]
    weights = "unet/diffusion_pytorch_model.safetensors"
    assert (robot / weights).read_bytes() != (both / weights).read_bytes()
    # SuSIE of the two: the subgoal model over a goal-conditioned policy of the same data
    gcbc = trainer.main(train_args(bridge_data, tmp_path / "gcbc", kind="gcbc", steps=2))
    for name, subgoals in (("robot", robot), ("both", both)):
        options = EvalOptions(agent_kwargs={"subgoal": str(subgoals), "policy": str(gcbc), "steps": 2},
                              out_dir=tmp_path / f"susie-{name}")
        result = evaluate_single_task("susie", "widowx-C", episodes=1, tasks=["spoon_in_bowl"], ep_len=3,
                                      options=options)
        assert result.results["complete"] and result.results["num_refused"] == 0


def test_a_mixture_draws_the_clip_share_from_the_seed_alone():
    from susie_bench.training.subgoal import Mixture

    class Part:
        ds = None

        def __init__(self, name: str, size: int):
            self.name, self.size = name, size

        def __len__(self) -> int:
            return self.size

        def __getitem__(self, index):
            return (self.name, index[0])

    mixture = Mixture(Part("robot", 50), Part("clips", 7), 0.6)
    draws = [mixture[(0, seed)] for seed in range(2000)]
    assert 0.56 < np.mean([name == "clips" for name, _ in draws]) < 0.64
    assert {i for name, i in draws if name == "clips"} == set(range(7))
    assert mixture[(3, 17)] == mixture[(9, 17)]  # the seed decides, not the index


def test_clips_are_refused_beside_calvin_data_and_in_place_of_clips(bridge_data, clips, tmp_path):
    from susie_bench.training import subgoal

    with pytest.raises(subgoal.TrainingError, match="--data is CALVIN data"):
        subgoal.main(subgoal_args(write_dataset(tmp_path / "calvin"), tmp_path / "a", clips=str(clips)))
    with pytest.raises(subgoal.TrainingError, match="not a video clip collection"):
        subgoal.main(subgoal_args(bridge_data, tmp_path / "b", clips=str(bridge_data)))


# -- Oracle GCBC in the WidowX scenes -----------------------------------------------------------------
def test_the_widowx_oracle_shows_the_task_done_and_leaves_the_env_as_it_was():
    import gymnasium as gym

    from susie_bench.experts.widowx.oracle import oracle_goal
    from susie_bench.tasks.widowx import TASKS_BY_NAME, trial_layout

    task = TASKS_BY_NAME["eggplant_on_plate"]
    envs = [gym.make("susie_bench/WidowXSinkA-v0").unwrapped for _ in range(2)]
    for env in envs:
        env.reset(options={"layout": trial_layout("eggplant_on_plate", 0)})
    first = envs[0]._observation()["rgb_static"]
    goal = oracle_goal(envs[0], task)
    assert goal.shape == first.shape and np.abs(goal.astype(int) - first).mean() > 1  # the eggplant moved
    np.testing.assert_array_equal(envs[0].get_state(), envs[1].get_state())
    actions = np.random.default_rng(0).uniform(ACTION_LOW, ACTION_HIGH, (5, 7)).astype(np.float32)
    for action in actions:  # the next steps are those of an env never asked
        a, b = envs[0].step(action)[0], envs[1].step(action)[0]
        np.testing.assert_array_equal(a["rgb_static"], b["rgb_static"])
    for env in envs:
        env.close()


def test_oracle_gcbc_trained_on_bridge_data_runs_a_widowx_trial(bridge_data, tmp_path):
    final = trainer.main(train_args(bridge_data, tmp_path / "oracle", kind="oracle-gcbc", steps=2))
    options = EvalOptions(agent_kwargs={"checkpoint": str(final)}, out_dir=tmp_path / "A")
    result = evaluate_single_task("oracle-gcbc", "widowx-A", episodes=1, tasks=["eggplant_on_plate"], ep_len=3,
                                  options=options)
    assert result.results["complete"] and result.results["num_refused"] == 0


# -- UniPi ---------------------------------------------------------------------------------------------
def test_unipis_models_train_on_widowx_data_and_act_in_a_widowx_scene(bridge_data, clips, tmp_path):
    from susie_bench.models.inverse_dynamics import InverseDynamicsModel
    from susie_bench.training import unipi

    def args(kind: str, data: Path, out: str):
        return unipi.TrainArgs(kind=kind, data=str(data), out=str(tmp_path / out), config="tiny", steps=2,
                               batch_size=2, num_workers=0, checkpoint_minutes=0.0, log_every=1, val_batches=1,
                               progress=False, samples=False, command=["test"])

    video = unipi.main(args("video", bridge_data, "video"))
    unipi.main(args("video", clips, "video-clips"))  # clips have no actions: the video model needs none
    dynamics = unipi.main(args("inverse-dynamics", bridge_data, "dynamics"))
    model = InverseDynamicsModel.from_pretrained(dynamics)
    assert model.config.action_convention == "bridge" and float(model.action_statistics.std.min()) > 0
    with pytest.raises(DatasetError, match="video clips have no actions"):
        unipi.main(args("inverse-dynamics", clips, "dynamics-clips"))
    options = EvalOptions(agent_kwargs={"video": str(video), "inverse_dynamics": str(dynamics), "steps": 2},
                          out_dir=tmp_path / "A")
    result = evaluate_single_task("unipi", "widowx-A", episodes=1, tasks=["eggplant_on_plate"], ep_len=3,
                                  options=options)
    assert result.results["complete"]
    actions = np.array([[0.0] * 6 + [0.7], [0.2, 0, 0, 0, 0, 0, 0.2]])
    from susie_bench.agents.policy_agent import env_actions

    np.testing.assert_array_equal(env_actions(actions, "bridge")[:, 6], [1.0, 0.0])
    assert env_actions(actions, "bridge")[1, 0] == np.float32(ACTION_HIGH[0])
    np.testing.assert_array_equal(env_actions(actions, "calvin")[:, 6], [1.0, 1.0])
