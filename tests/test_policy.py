"""The diffusion policy family: learning, sampling, temporal ensembling, checkpoints, the trainer
(exact resume, bad input) and the agents built on it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from susie_bench.agents.lcbc import LCBCAgent
from susie_bench.agents.oracle_gcbc import OracleGCBCAgent
from susie_bench.agents.policy_agent import TemporalEnsemble
from susie_bench.cli import main as cli
from susie_bench.data import calvin_format
from susie_bench.data.calvin_dataset import DatasetError
from susie_bench.models.checkpoint import CheckpointError
from susie_bench.models.diffusion_policy import DiffusionPolicy, named_config
from susie_bench.training import policy as trainer

SIZE = 32  # the tiny config's image side


def write_dataset(root: Path, frames: int = 24, language: bool = True, seed: int = 0) -> Path:
    """A small dataset in CALVIN's layout: two recordings of distinct random 32 px images with
    random actions, and (with ``language``) one labelled window per recording."""
    rng = np.random.default_rng(seed)
    for split, first in (("training", 100), ("validation", 500)):
        split_dir = root / split
        half = frames // 2
        ranges = [(first, first + half - 1), (first + half, first + frames - 1)]
        for start, end in ranges:
            for i in range(start, end + 1):
                actions = rng.uniform(-0.8, 0.8, 7)
                actions[6] = 1.0 if rng.random() < 0.5 else -1.0
                calvin_format.save_frame(calvin_format.frame_path(split_dir, i), {
                    "actions": actions, "rel_actions": actions, "robot_obs": rng.normal(size=15),
                    "scene_obs": rng.normal(size=24),
                    "rgb_static": rng.integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8),
                    "rgb_gripper": rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)})
        calvin_format.save_npy(split_dir / calvin_format.EP_START_END_FILE, np.array(ranges))
        calvin_format.save_npy(split_dir / calvin_format.SCENE_INFO_FILE, {"calvin_scene_A": [first, first + frames - 1]})
        if language:
            windows = [(s + 1, e) for s, e in ranges]
            sentences = ["open the drawer", "turn on the led light"]
            lang = calvin_format.language_annotations(windows, sentences, ["open_drawer", "turn_on_led"],
                                               rng.normal(size=(2, 384)).astype(np.float32))
            calvin_format.save_npy(split_dir / calvin_format.LANG_DIR / calvin_format.LANG_FILE, lang)
    return root


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("policy_data"))


def tiny_batch(conditioning: str, n: int = 5, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"rgb_static": torch.randint(0, 256, (n, 3, SIZE, SIZE), dtype=torch.uint8, generator=g),
            "goal_rgb_static": torch.randint(0, 256, (n, 3, SIZE, SIZE), dtype=torch.uint8, generator=g),
            "lang_emb": torch.randn(n, 384, generator=g), "mask": torch.zeros(n, 1, SIZE, SIZE),
            "actions": torch.rand(n, 4, 7, generator=g) * 2 - 1,
            "robot_obs": torch.randn(n, 15, generator=g), "goal_robot_obs": torch.randn(n, 15, generator=g)}


def train_args(data: Path, out: Path, kind: str = "lcbc", **overrides) -> trainer.TrainArgs:
    settings = dict(kind=kind, data=str(data), out=str(out), config="tiny", steps=6, batch_size=4, num_workers=0,
                    checkpoint_minutes=0.0, log_every=1, val_batches=1, progress=False, command=["test"])
    return trainer.TrainArgs(**{**settings, **overrides})


# -- the model ------------------------------------------------------------------------------------
def test_overfitting_a_tiny_dataset_reproduces_the_recorded_actions():
    torch.manual_seed(0)
    model = DiffusionPolicy(named_config("tiny", "language"))
    batch = tiny_batch("language", n=6)
    model.eval()
    assert float((model.sample(batch) - batch["actions"]).abs().mean()) > 0.3
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    model.train()
    for step in range(400):
        loss, _ = model.compute_loss(batch, torch.Generator().manual_seed(step), augment=False)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    model.eval()
    with torch.no_grad():  # from ~7 at the start; epsilon at the smallest noise levels stays hard
        losses = [float(model.compute_loss(batch, torch.Generator().manual_seed(k), augment=False)[0]) for k in range(10)]
    assert np.mean(losses) < 1.6
    assert float((model.sample(batch) - batch["actions"]).abs().mean()) < 0.15


def test_state_prediction_loss_fits_the_standardised_states():
    """The auxiliary loss regresses the standardised state of observation and goal from the
    embedding (here each state is its image's mean brightness) and adds to the action loss."""
    import dataclasses

    torch.manual_seed(0)
    config = dataclasses.replace(named_config("tiny", "goal"), state_prediction_weight=1.0, state_dim=2)
    model = DiffusionPolicy(config)
    batch = {k: v for k, v in tiny_batch("goal", n=16).items() if k != "goal_robot_obs"}
    with pytest.raises(ValueError, match="goal_robot_obs"):
        model.compute_loss(batch)

    def brightness(images):
        level = images.float().mean(dim=(1, 2, 3)) / 255
        return torch.stack([level, -level], dim=1)

    batch |= {"robot_obs": brightness(batch["rgb_static"]), "goal_robot_obs": brightness(batch["goal_rgb_static"])}
    with pytest.raises(ValueError, match="for 2-d state"):
        model.set_state_statistics(np.zeros(3), np.ones(3))
    stacked = torch.cat([batch["robot_obs"], batch["goal_robot_obs"]])
    model.set_state_statistics(stacked.mean(0), stacked.std(0))
    _, info = model.compute_loss(batch, torch.Generator().manual_seed(0), augment=False)
    assert info["loss"] == pytest.approx(info["action_loss"] + info["state_loss"], rel=1e-5)
    assert info["state_loss"] > 0.5  # standardised targets, an untrained head
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for step in range(150):
        loss, info = model.compute_loss(batch, torch.Generator().manual_seed(step), augment=False)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert info["state_loss"] < 0.1
    assert "state_mean" in DiffusionPolicy(config).state_dict()  # saved with the weights


@pytest.mark.parametrize("conditioning", ["goal", "language", "language_mask"])
def test_conditioning_changes_the_prediction_and_sampling_is_deterministic(conditioning):
    torch.manual_seed(0)
    model = DiffusionPolicy(named_config("tiny", conditioning))
    for p in model.parameters():  # FiLM starts at zero: give every input a say
        torch.nn.init.normal_(p, std=0.2)
    model.eval()
    batch = tiny_batch(conditioning)
    first, second = model.sample(batch), model.sample(batch)
    assert torch.equal(first, second)
    assert first.shape == (5, 4, 7) and float(first.abs().max()) <= 2.0
    other = dict(batch)
    key = {"goal": "goal_rgb_static", "language": "lang_emb", "language_mask": "mask"}[conditioning]
    other[key] = torch.ones_like(batch[key]) if key == "mask" else batch[key].flip(0)
    assert not torch.allclose(model.sample(other), first)


def test_each_sample_draws_its_noise_from_its_own_generator():
    model = DiffusionPolicy(named_config("tiny", "language")).eval()
    batch = tiny_batch("language", n=3)
    together = model.sample(batch, [torch.Generator().manual_seed(s) for s in (7, 8, 9)])
    alone = model.sample({k: v[1:2] for k, v in batch.items()}, [torch.Generator().manual_seed(8)])
    torch.testing.assert_close(together[1:2], alone)


def test_wrong_image_size_is_a_clear_error():
    model = DiffusionPolicy(named_config("tiny", "language"))
    batch = tiny_batch("language")
    batch["rgb_static"] = torch.zeros(5, 3, 48, 48, dtype=torch.uint8)
    with pytest.raises(ValueError, match="image_size=32"):
        model.compute_loss(batch)


def test_temporal_ensembling_averages_exactly_the_overlapping_predictions():
    ensemble = TemporalEnsemble(horizon=4)
    chunks = [np.arange(4 * 7, dtype=float).reshape(4, 7) + 100 * k for k in range(6)]
    executed = [ensemble.add(c) for c in chunks]
    # step t averages element (t - k) of the chunk made at step k, for the last 4 chunks
    for t in range(6):
        expected = np.mean([chunks[k][t - k] for k in range(max(0, t - 3), t + 1)], axis=0)
        np.testing.assert_array_equal(executed[t], expected)
    ensemble.clear()
    np.testing.assert_array_equal(ensemble.add(chunks[0]), chunks[0][0])


# -- checkpoints ----------------------------------------------------------------------------------
def test_checkpoint_round_trip_gives_identical_actions(tmp_path):
    model = DiffusionPolicy(named_config("tiny", "goal")).eval()
    path = model.save_pretrained(tmp_path / "m", {"step": 1})
    loaded = DiffusionPolicy.from_pretrained(path)
    batch = tiny_batch("goal")
    torch.testing.assert_close(loaded.sample(batch), model.sample(batch), rtol=0, atol=0)
    assert loaded.meta == {"step": 1}
    half = DiffusionPolicy.from_pretrained(model.save_pretrained(tmp_path / "fp16", {}, dtype=torch.float16))
    torch.testing.assert_close(half.sample(batch), model.sample(batch), rtol=0, atol=0.05)


def test_missing_corrupt_and_mismatched_checkpoints_are_named(tmp_path):
    with pytest.raises(CheckpointError, match="no such model directory"):
        DiffusionPolicy.from_pretrained(tmp_path / "nowhere")
    path = DiffusionPolicy(named_config("tiny", "goal")).save_pretrained(tmp_path / "m", {})
    (path / "model.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(CheckpointError, match="model.safetensors"):
        DiffusionPolicy.from_pretrained(path)
    path = DiffusionPolicy(named_config("tiny", "goal")).save_pretrained(tmp_path / "goal", {})
    with pytest.raises(CheckpointError, match="needs 'language'"):
        LCBCAgent(checkpoint=path)
    config = json.loads((path / "config.json").read_text())
    config["config"]["widths"] = [8, 32]
    (path / "config.json").write_text(json.dumps(config))
    with pytest.raises(CheckpointError, match="does not match its config.json"):
        DiffusionPolicy.from_pretrained(path)


# -- the trainer ----------------------------------------------------------------------------------
def test_training_writes_checkpoints_metrics_and_a_loss_curve(data, tmp_path):
    final = trainer.main(train_args(data, tmp_path / "run"))
    assert final == tmp_path / "run" / "checkpoints" / "0000006" / "model"
    meta = json.loads((final / "meta.json").read_text())
    assert meta["step"] == 6 and meta["command"] == "test" and len(meta["data_fingerprint"]) == 64
    assert "git_revision" in meta["git"]
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("step,loss") and len(rows) == 7 and rows[-1].split(",")[4]  # val loss logged
    assert (tmp_path / "run" / "loss.png").stat().st_size > 1000
    kept = sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir() if p.is_dir())
    assert kept == ["0000005", "0000006"]
    LCBCAgent(checkpoint=final)  # the agent loads what the trainer wrote


def test_a_killed_run_resumes_to_the_same_weights(data, tmp_path, train_killed_after_checkpoint):
    uninterrupted = trainer.main(train_args(data, tmp_path / "a", kind="gcbc"))
    train_killed_after_checkpoint(trainer, train_args(data, tmp_path / "b", kind="gcbc"), step=3)
    resumed = trainer.main(train_args(data, tmp_path / "b", kind="gcbc", resume=True))
    from safetensors.torch import load_file

    a, b = load_file(uninterrupted / "model.safetensors"), load_file(resumed / "model.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert (tmp_path / "a" / "metrics.csv").read_text().count("\n") == (tmp_path / "b" / "metrics.csv").read_text().count("\n")


def test_resume_refuses_changed_settings_and_a_used_directory(data, tmp_path):
    trainer.main(train_args(data, tmp_path / "run", steps=2))
    with pytest.raises(trainer.TrainingError, match="not empty"):
        trainer.main(train_args(data, tmp_path / "run", steps=2))
    with pytest.raises(trainer.TrainingError, match="other settings.*steps"):
        trainer.main(train_args(data, tmp_path / "run", steps=3, resume=True))


def test_lcbc_on_data_without_language_names_the_file(tmp_path):
    root = write_dataset(tmp_path / "nolang", language=False)
    with pytest.raises(DatasetError, match="auto_lang_ann.npy: no language annotations"):
        trainer.main(train_args(root, tmp_path / "run"))


def test_train_command(data, tmp_path, capsys):
    assert cli(["train", "oracle-gcbc", "--data", str(data), "--config", "tiny", "--steps", "2", "--batch-size", "2",
                "--num-workers", "0", "--out", str(tmp_path / "run"), "--no-progress"]) == 0
    assert "model:" in capsys.readouterr().out
    assert cli(["train", "lcbc", "--data", str(tmp_path / "missing"), "--config", "tiny", "--out",
                str(tmp_path / "r2"), "--no-progress"]) == 2
    assert "missing" in capsys.readouterr().err


# -- agents ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def lcbc_checkpoint(tmp_path_factory) -> Path:
    model = DiffusionPolicy(named_config("tiny", "language"))
    for p in model.parameters():
        torch.nn.init.normal_(p, std=0.2)
    return model.save_pretrained(tmp_path_factory.mktemp("ckpt") / "lcbc", {})


def fake_obs(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"rgb_static": rng.integers(0, 256, (200, 200, 3), dtype=np.uint8)}


@pytest.mark.parametrize("deterministic", [True, False])
def test_act_batch_equals_act_per_slot_to_the_bit(lcbc_checkpoint, deterministic):
    """A slot's actions do not depend on which or how many other chains share the call (the
    worker count decides that), not even in the last bit: a deterministic policy would
    otherwise follow another trajectory."""
    instructions = ["open the drawer", "push the sliding door to the left", "turn on the led light",
                    *[f"lift the block {k}" for k in range(5)]]
    batched = LCBCAgent(checkpoint=lcbc_checkpoint, deterministic=deterministic)
    for slot, text in enumerate(instructions):
        batched.seed(10 + slot, slot=slot)
        batched.reset(text, slot=slot)
    # 3 chains in the first calls, then all 8 (a row count that rounds differently unpadded)
    together = [batched.act_batch([fake_obs(t * 10 + s) for s in range(n)], list(range(n)))
                for t, n in enumerate([3, 3, 8, 8, 3])]
    for slot, text in enumerate(instructions[:3]):
        alone = LCBCAgent(checkpoint=lcbc_checkpoint, deterministic=deterministic)
        alone.seed(10 + slot)
        alone.reset(text)
        for t in range(5):
            np.testing.assert_array_equal(alone.act(fake_obs(t * 10 + slot)), together[t][slot])
    assert set(np.unique(np.concatenate(together)[:, 6])) <= {-1.0, 1.0}  # binarised gripper


def test_policy_agents_run_a_chain_through_the_harness(lcbc_checkpoint, tmp_path):
    from susie_bench.evaluation import evaluate

    result = evaluate("lcbc", "calvin-D", 1, ep_len=5, agent_kwargs={"checkpoint": str(lcbc_checkpoint)},
                      out_dir=tmp_path / "lcbc", progress=False)
    assert len(result.chains) == 1 and result.chains[0]["status"] != "agent_error"
    goal = DiffusionPolicy(named_config("tiny", "goal")).save_pretrained(tmp_path / "goal", {})
    result = evaluate("oracle-gcbc", "calvin-D", 1, ep_len=5, agent_kwargs={"checkpoint": str(goal)},
                      out_dir=tmp_path / "oracle", progress=False)
    assert len(result.chains) == 1 and result.chains[0]["status"] != "agent_error"
    assert OracleGCBCAgent.obs_mode == "rgb"


def test_results_name_the_weights_and_resume_refuses_changed_ones(lcbc_checkpoint, tmp_path):
    """results.json records each model directory the agent loads with the digest of its configs
    and weights (the same for an agent given by name or as an instance); rewording meta.json
    does not change it, new weights do, and --resume then refuses the run."""
    import shutil

    from susie_bench.evaluation import evaluate
    from susie_bench.evaluation.errors import RunConfigError
    from susie_bench.provenance import model_dir_sha256

    ckpt, out = tmp_path / "lcbc", tmp_path / "run"
    shutil.copytree(lcbc_checkpoint, ckpt)
    run = {"env_id": "calvin-D", "num_chains": 2, "ep_len": 2, "agent_kwargs": {"checkpoint": str(ckpt)},
           "progress": False}
    result = evaluate("lcbc", out_dir=out, **run)
    digest = model_dir_sha256(ckpt)
    assert result.results["agent_checkpoints"] == {"checkpoint": {"path": str(ckpt), "sha256": digest}}
    instance = evaluate(LCBCAgent(checkpoint=ckpt), "calvin-D", 1, ep_len=1, progress=False)
    assert instance.results["agent_checkpoints"] == result.results["agent_checkpoints"]

    (ckpt / "meta.json").write_text('{"note": "reworded"}\n')
    assert model_dir_sha256(ckpt) == digest
    evaluate("lcbc", out_dir=out, resume=True, **run)  # same weights: resumes (nothing left to do)
    DiffusionPolicy(named_config("tiny", "language")).save_pretrained(ckpt, {})
    assert model_dir_sha256(ckpt) != digest
    with pytest.raises(RunConfigError, match="agent_checkpoints"):
        evaluate("lcbc", out_dir=out, resume=True, **run)

    # A results.json from before the digests were recorded resumes unchecked.
    stored = json.loads((out / "results.json").read_text())
    del stored["agent_checkpoints"]
    (out / "results.json").write_text(json.dumps(stored))
    assert evaluate("lcbc", out_dir=out, resume=True, **run).results["complete"]


def test_a_missing_model_directory_is_refused_before_the_run_starts(tmp_path):
    from susie_bench.evaluation import evaluate
    from susie_bench.evaluation.errors import RunConfigError

    with pytest.raises(RunConfigError, match=r"checkpoint=.*missing: no such model directory"):
        evaluate("lcbc", "calvin-D", 1, ep_len=1, agent_kwargs={"checkpoint": str(tmp_path / "missing")},
                 out_dir=tmp_path / "run", progress=False)
    assert not (tmp_path / "run" / "results.json").exists()


def test_an_unreadable_checkpoint_fails_the_run_with_its_file_named(tmp_path, capsys):
    corrupt = shutil.copytree(LCBCAgent.model_dirs()["checkpoint"], tmp_path / "corrupt")
    (corrupt / "model.safetensors").write_bytes(b"not a safetensors file")
    out = tmp_path / "run"
    assert cli(["run", "--agent", "lcbc", "--agent-kwarg", f"checkpoint={corrupt}", "--env", "calvin-D",
                "--num-chains", "1", "--ep-len", "1", "--out", str(out), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert f"agent lcbc could not be built: {corrupt / 'model.safetensors'}: unreadable" in err
    assert "Traceback" not in err and "is incomplete" in err
    assert json.loads((out / "results.json").read_text())["complete"] is False


def test_a_shipped_checkpoint_is_named_inside_the_package():
    from susie_bench.agents.susie import SusieAgent
    from susie_bench.evaluation import evaluate
    from susie_bench.provenance import model_dir_sha256

    shipped = LCBCAgent.model_dirs()["checkpoint"]
    result = evaluate("lcbc", "calvin-D", 1, ep_len=1, progress=False)
    assert result.results["agent_checkpoints"] == {
        "checkpoint": {"path": "susie_bench/checkpoints/lcbc-cpu", "sha256": model_dir_sha256(shipped)}}
    assert {option: path.name for option, path in SusieAgent.model_dirs().items()} == {
        "subgoal": "subgoal-cpu", "policy": "gcbc-cpu"}
    assert evaluate("random", "calvin-D", 1, ep_len=1, progress=False).results["agent_checkpoints"] == {}


# -- MOO ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def button_split(tmp_path_factory) -> Path:
    """100 frames of scene D at 32 px in which the fake expert presses the button, every window
    labelled."""
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from susie_bench.collection.calvin import CollectConfig, collect_split

    root = tmp_path_factory.mktemp("moo_policy")
    config = CollectConfig(split="training", parts=(("D", 100),), seed=5, episode_len=100, coverage=1.0,
                           expert="fake_expert", static_size=SIZE, gripper_size=16)
    collect_split(root, config, progress=False, embed_fn=lambda s: np.zeros((len(s), 384), np.float32))
    return root


def test_moo_samples_mark_the_button_and_mask_the_instruction(button_split):
    from susie_bench.data.boxes import build_boxes
    from susie_bench.data.moo import BoxNoise, MooTrainingDataset
    from susie_bench.data.torch_dataset import CalvinTrainingDataset

    base = CalvinTrainingDataset(button_split, labelled_only=True, image_keys=("rgb_static",), goal_keys=())
    boxes = build_boxes(base.ds, progress=False)
    fake_embed = lambda texts: np.stack([np.full(384, len(t), np.float32) for t in texts])  # noqa: E731
    exact = MooTrainingDataset(base, boxes, SIZE, fake_embed, BoxNoise(0.0, 0.0, 0.0, 0.0), language_dropout=0.0)
    sample = exact[(0, 1)]
    assert "object of interest" in sample["instruction"] and "button" not in sample["instruction"]
    assert float(sample["lang_emb"][0]) == len(sample["instruction"])
    mask = sample["mask"][0].numpy()
    assert mask.shape == (SIZE, SIZE) and mask.max() == 1.0
    rows, cols = np.nonzero(mask == 1.0)
    object_box, _ = boxes.boxes(base.ds.annotations[0].start, 0)
    cx, cy = (object_box[0] + object_box[2]) / 2, (object_box[1] + object_box[3]) / 2
    assert abs(cols.mean() + 0.5 - cx * SIZE / boxes.size) <= 1 and abs(rows.mean() + 0.5 - cy * SIZE / boxes.size) <= 1
    noisy = MooTrainingDataset(base, boxes, SIZE, fake_embed, BoxNoise(miss_rate=0.5))
    draws = [noisy[(0, seed)]["mask"] for seed in range(40)]
    assert torch.equal(noisy[(0, 3)]["mask"], draws[3])  # a function of the seed
    misses = sum(float(d.max()) == 0.0 for d in draws)
    assert 8 <= misses <= 32
    # Language dropout blanks instruction and embedding together, leaving the mask's draw as it was.
    blanking = MooTrainingDataset(base, boxes, SIZE, fake_embed, BoxNoise(miss_rate=0.5), language_dropout=0.5)
    samples = [blanking[(0, seed)] for seed in range(40)]
    assert all(torch.equal(s["mask"], d) for s, d in zip(samples, draws))
    blank = [s for s in samples if s["instruction"] == ""]
    assert 8 <= len(blank) <= 32 and all(float(s["lang_emb"].abs().sum()) == 0.0 for s in blank)
    assert all(float(s["lang_emb"][0]) == len(s["instruction"]) > 0 for s in samples if s["instruction"])
    with pytest.raises(ValueError, match="language_dropout"):
        MooTrainingDataset(base, boxes, SIZE, fake_embed, language_dropout=1.0)


def test_moo_trains_and_acts(button_split, tmp_path):
    from susie_bench.evaluation import evaluate

    final = trainer.main(train_args(button_split, tmp_path / "moo", kind="moo", steps=2))
    result = evaluate("moo", "calvin-D", 1, ep_len=3, agent_kwargs={"checkpoint": str(final)},
                      out_dir=tmp_path / "eval", progress=False)
    assert len(result.chains) == 1 and result.chains[0]["status"] != "agent_error"


def test_export_writes_a_half_precision_copy_that_loads(tmp_path, capsys):
    model = DiffusionPolicy(named_config("tiny", "goal")).eval()
    src = model.save_pretrained(tmp_path / "m", {"step": 3})
    assert cli(["export", str(src), str(tmp_path / "ship")]) == 0
    shipped = DiffusionPolicy.from_pretrained(tmp_path / "ship")
    assert shipped.meta["step"] == 3 and shipped.meta["exported_dtype"] == "float16"
    assert (tmp_path / "ship" / "model.safetensors").stat().st_size < 0.6 * (src / "model.safetensors").stat().st_size
    assert cli(["export", str(tmp_path / "missing"), str(tmp_path / "x")]) == 2
    assert "missing" in capsys.readouterr().err


def test_two_processes_train_through_one_code_path(data, tmp_path):
    """The Accelerate path on CPU: torchrun starts two processes (gloo), each step's batch is
    split between them and DDP averages their gradients; only the main process writes."""
    import os
    import subprocess
    import sys

    import signal

    out = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    # In a session of its own, so that a hang kills torchrun's ranks too: they hold the pipes,
    # and a timeout that killed torchrun alone would wait on them forever.
    run = subprocess.Popen([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "-m",
                            "susie_bench.training.policy", "gcbc", "--data", str(data), "--config", "tiny", "--steps",
                            "3", "--batch-size", "4", "--num-workers", "0", "--out", str(out), "--no-progress"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        stdout, stderr = run.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        os.killpg(run.pid, signal.SIGKILL)
        stdout, stderr = run.communicate()
        pytest.fail(f"two-process training did not finish in 300 s:\n{stderr[-3000:]}")
    assert run.returncode == 0, stderr[-3000:]
    assert stdout.count("checkpoints/0000003/model") == 2  # both processes finish the same run
    assert DiffusionPolicy.from_pretrained(out / "checkpoints" / "0000003" / "model").meta["step"] == 3
    assert (out / "metrics.csv").read_text().count("\n") == 2  # header + step 3, written once


def test_calvins_own_200px_files_are_read_at_the_models_size(tmp_path):
    import sys

    sys.path.insert(0, str(Path(__file__).parent))
    from test_data import write_calvin_fixture

    from susie_bench.data.images import resize_rgb
    from susie_bench.data.torch_dataset import CalvinTrainingDataset

    truth = write_calvin_fixture(tmp_path)
    samples = CalvinTrainingDataset(tmp_path, image_keys=("rgb_static",), goal_keys=("rgb_static",), image_size=SIZE,
                                    cache=False)
    sample = samples[(0, 5)]
    assert sample["rgb_static"].shape == sample["goal_rgb_static"].shape == (3, SIZE, SIZE)
    expected = resize_rgb(truth[("training", int(sample["frame_id"]))]["rgb_static"], SIZE)
    np.testing.assert_array_equal(sample["rgb_static"].permute(1, 2, 0).numpy(), expected)
    assert samples[(0, 5)]["goal_offset"] == sample["goal_offset"]  # the goal draw is the seed's


def test_loss_curve_uses_a_log_axis_only_for_positive_losses(tmp_path, monkeypatch):
    """A likelihood's loss goes below 0 (the inverse dynamics model's), which a log axis hides."""
    from matplotlib.axes import Axes

    from susie_bench.training.common import plot_loss_curve

    scales = []
    monkeypatch.setattr(Axes, "set_yscale", lambda self, scale, **kw: scales.append(scale))
    for name, losses in (("positive", [1.0, 0.5, 0.2]), ("likelihood", [1.0, 0.1, -0.4])):
        csv_path = tmp_path / f"{name}.csv"
        csv_path.write_text("step,loss,val_loss\n" + "".join(f"{k + 1},{v},\n" for k, v in enumerate(losses)))
        plot_loss_curve(csv_path, tmp_path / f"{name}.png", title=name)
        assert (tmp_path / f"{name}.png").stat().st_size > 1000
    assert scales == ["log"]


# -- fine-tuning options --------------------------------------------------------------------------
def test_paraphrases_draw_every_sentence_of_the_windows_task(tmp_path):
    """With ``paraphrases`` a window's samples carry any sentence the split has for its task
    (and its embedding), drawn from the sample's seed; without, only the window's own."""
    from susie_bench.data.torch_dataset import CalvinTrainingDataset

    root = write_dataset(tmp_path / "data")
    split = root / "training"
    sentences = ["open the drawer", "turn on the led light", "pull the drawer open"]
    embeddings = np.random.default_rng(1).normal(size=(3, 384)).astype(np.float32)
    lang = calvin_format.language_annotations([(101, 111), (113, 123), (103, 109)], sentences,
                                       ["open_drawer", "turn_on_led", "open_drawer"], embeddings)
    calvin_format.save_npy(split / calvin_format.LANG_DIR / calvin_format.LANG_FILE, lang)
    kwargs = dict(labelled_only=True, image_keys=("rgb_static",), goal_keys=(), cache=False)
    plain = CalvinTrainingDataset(root, **kwargs)
    drawn = CalvinTrainingDataset(root, paraphrases=True, **kwargs)
    first_window, led_window = 0, 11  # sample 0 lies in window 0, sample 11 in window 1
    assert {plain[(first_window, s)]["instruction"] for s in range(30)} == {"open the drawer"}
    seen = {}
    for s in range(30):
        sample = drawn[(first_window, s)]
        seen[sample["instruction"]] = sample["lang_emb"]
        assert drawn[(first_window, s)]["instruction"] == sample["instruction"]  # a function of the seed
    assert set(seen) == {"open the drawer", "pull the drawer open"}
    for sentence, emb in seen.items():
        assert torch.equal(emb, torch.from_numpy(embeddings[sentences.index(sentence)]))
    assert {drawn[(led_window, s)]["instruction"] for s in range(30)} == {"turn on the led light"}
    # The goal offsets are drawn first from the same seed, so they do not change.
    assert all(drawn[(5, s)]["goal_offset"] == plain[(5, s)]["goal_offset"] for s in range(10))


def test_paraphrases_are_refused_for_goal_conditioned_policies(data, tmp_path):
    with pytest.raises(trainer.TrainingError, match="--paraphrases"):
        trainer.main(train_args(data, tmp_path / "run", kind="gcbc", paraphrases=True))
    assert not (tmp_path / "run").exists()  # refused before the run directory is made


def test_init_from_starts_from_the_given_weights_and_records_them(data, tmp_path):
    from safetensors.torch import load_file

    first = trainer.main(train_args(data, tmp_path / "first"))
    # One step at the warmup's learning rate 0: the weights (and EMA) stay the loaded ones.
    tuned = trainer.main(train_args(data, tmp_path / "tuned", steps=1, init_from=str(first), paraphrases=True))
    a, b = load_file(first / "model.safetensors"), load_file(tuned / "model.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    scratch = trainer.main(train_args(data, tmp_path / "scratch", steps=1))
    c = load_file(scratch / "model.safetensors")
    assert not all(torch.equal(a[k], c[k]) for k in a)  # the check above can fail
    recorded = json.loads((tuned / "meta.json").read_text())["init_from"]
    assert recorded["path"] == str(first.resolve()) and recorded["step"] == 6 and recorded["command"] == "test"
    with pytest.raises(trainer.TrainingError, match="other settings.*init_from"):
        trainer.main(train_args(data, tmp_path / "tuned", steps=1, init_from=str(scratch), paraphrases=True,
                                resume=True))
    goal_policy = DiffusionPolicy(named_config("tiny", "goal")).save_pretrained(tmp_path / "goal", {})
    with pytest.raises(trainer.TrainingError, match=r"goal/config.json: --init-from .* differs in conditioning 'goal'"):
        trainer.main(train_args(data, tmp_path / "wrong", init_from=str(goal_policy)))
    assert not (tmp_path / "wrong").exists()  # refused before the run directory is made
    with pytest.raises(CheckpointError, match="missing: no such model directory"):
        trainer.main(train_args(data, tmp_path / "none", init_from=str(tmp_path / "missing")))


def test_cosine_schedule_decays_to_zero_after_the_warmup(data, tmp_path):
    def learning_rates(run: Path) -> list[float]:
        rows = (run / "metrics.csv").read_text().splitlines()[1:]
        return [float(row.split(",")[2]) for row in rows]

    warmup = trainer.TRAIN_PRESETS["tiny"]["warmup_steps"]
    steps = warmup + 6
    constant = learning_rates(trainer.main(train_args(data, tmp_path / "constant", steps=steps)).parents[2])
    cosine = learning_rates(trainer.main(train_args(data, tmp_path / "cosine", steps=steps,
                                                    lr_schedule="cosine")).parents[2])
    assert cosine[:warmup] == pytest.approx(constant[:warmup])  # the same warmup
    assert constant[-1] == pytest.approx(trainer.LEARNING_RATE)
    assert cosine[warmup - 1] == pytest.approx(trainer.LEARNING_RATE)
    assert all(later < earlier for earlier, later in zip(cosine[warmup - 1:], cosine[warmup:]))
    assert cosine[-1] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(trainer.TrainingError, match="learning-rate schedule 'step'"):
        trainer.main(train_args(data, tmp_path / "bad", lr_schedule="step"))


# -- the recipe study's variants: a regression head, other sizes, no ensembling, kept checkpoints ---
def test_a_regression_head_fits_the_chunks_and_has_nothing_to_sample(tmp_path):
    torch.manual_seed(0)
    config = named_config("tiny", "language", action_head="regression", horizon=2)
    model = DiffusionPolicy(config)
    batch = tiny_batch("language", n=6) | {"actions": torch.rand(6, 2, 7, generator=torch.Generator().manual_seed(1))}
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for step in range(300):
        loss, _ = model.compute_loss(batch, torch.Generator().manual_seed(step), augment=False)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    model.eval()
    assert float((model.sample(batch) - batch["actions"]).abs().mean()) < 0.1
    with pytest.raises(ValueError, match="nothing to sample"):
        model.sample(batch, [torch.Generator() for _ in range(6)])
    path = model.save_pretrained(tmp_path / "m", {})
    assert json.loads((path / "config.json").read_text())["config"]["action_head"] == "regression"
    with pytest.raises(CheckpointError, match="nothing to sample"):
        LCBCAgent(checkpoint=path, deterministic=False)
    assert LCBCAgent(checkpoint=path).deterministic  # unset: whatever the agent's default for a diffusion head


def test_a_config_written_before_the_action_head_option_is_unchanged():
    """The default head is not written, so the shipped configs (and run.json files) made before
    the option stay byte for byte what they were."""
    assert "action_head" not in named_config("cpu", "language").to_dict()
    assert named_config("cpu", "language", action_head="regression").to_dict()["action_head"] == "regression"
    with pytest.raises(ValueError, match="action_head"):
        named_config("tiny", "goal", action_head="gmm")


def test_without_ensembling_the_newest_chunks_first_action_is_taken():
    ensemble = TemporalEnsemble(horizon=4, window=1)
    chunks = [np.arange(4 * 7, dtype=float).reshape(4, 7) + 100 * k for k in range(3)]
    for chunk in chunks:
        np.testing.assert_array_equal(ensemble.add(chunk), chunk[0])
    with pytest.raises(ValueError, match="window of 5"):
        TemporalEnsemble(horizon=4, window=5)


def test_architecture_options_reach_the_model_and_the_samples(data, tmp_path):
    final = trainer.main(train_args(data, tmp_path / "run", steps=2, action_head="regression", image_size=24,
                                    horizon=2))
    policy = DiffusionPolicy.from_pretrained(final)
    assert (policy.config.action_head, policy.config.image_size, policy.config.horizon) == ("regression", 24, 2)
    agent = LCBCAgent(checkpoint=final, ensemble=False)
    agent.reset("open the drawer")
    action = agent.act({"rgb_static": np.zeros((SIZE, SIZE, 3), np.uint8)})
    assert action.shape == (7,)
    with pytest.raises(trainer.TrainingError, match="image_size"):
        trainer.main(train_args(data, tmp_path / "bad", image_size=8))


def test_keep_every_keeps_a_learning_curves_checkpoints(data, tmp_path):
    trainer.main(train_args(data, tmp_path / "run", steps=6, keep_every=2, checkpoint_minutes=60.0))
    kept = sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir() if p.is_dir())
    assert kept == ["0000002", "0000004", "0000006"]
    with pytest.raises(trainer.TrainingError, match="keep-every 3"):
        trainer.main(train_args(data, tmp_path / "bad", keep_every=3, log_every=2))


def test_images_read_from_the_frame_files_give_the_same_samples(data, tmp_path):
    from susie_bench.data.torch_dataset import CalvinTrainingDataset

    packed = CalvinTrainingDataset(data, labelled_only=True, image_keys=("rgb_static",),
                                   cache_dir=tmp_path / "all")
    small = CalvinTrainingDataset(data, labelled_only=True, image_keys=("rgb_static",), pack_images=False,
                                  cache_dir=tmp_path / "small")
    assert small.packed.meta["keys"] == ["rel_actions", "robot_obs"]
    for index in [(0, 1), (5, 2), (len(small) - 1, 3)]:
        a, b = packed[index], small[index]
        for key in ("rgb_static", "goal_rgb_static", "actions", "robot_obs"):
            assert torch.equal(a[key], b[key]), key
    a = trainer.main(train_args(data, tmp_path / "a", steps=3))
    b = trainer.main(train_args(data, tmp_path / "b", steps=3, pack_images=False))
    from safetensors.torch import load_file

    wa, wb = load_file(a / "model.safetensors"), load_file(b / "model.safetensors")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_a_pack_that_does_not_fit_the_disk_is_refused_before_it_starts(data, tmp_path, monkeypatch):
    import shutil as shutil_module
    from collections import namedtuple

    from susie_bench.data.torch_dataset import CalvinTrainingDataset

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil_module, "disk_usage", lambda path: usage(10**6, 10**6 - 1000, 1000))
    with pytest.raises(DatasetError, match="GB free.*--no-pack-images"):
        CalvinTrainingDataset(data, cache_dir=tmp_path / "pack")
    assert not (tmp_path / "pack").exists()


def test_grounding_maps_a_new_phrasing_onto_a_trained_sentence_of_its_task(data, tmp_path):
    from susie_bench.text_encoder import embed

    final = trainer.main(train_args(data, tmp_path / "run", steps=2))
    meta = json.loads((final / "meta.json").read_text())
    assert meta["instructions"] == {"open_drawer": ["open the drawer"], "turn_on_led": ["turn on the led light"]}
    grounded, raw = LCBCAgent(checkpoint=final, grounding="nearest-task"), LCBCAgent(checkpoint=final)
    discriminant = LCBCAgent(checkpoint=final, grounding="discriminant")
    for phrasing, trained in (("pull the drawer out", "open the drawer"), ("switch the green led on",
                                                                             "turn on the led light")):
        np.testing.assert_array_equal(grounded.condition_embedding(phrasing), embed([trained])[0])
        np.testing.assert_array_equal(discriminant.condition_embedding(phrasing), embed([trained])[0])
        np.testing.assert_array_equal(raw.condition_embedding(phrasing), embed([phrasing])[0])
    with pytest.raises(ValueError, match="grounding must be one of"):
        LCBCAgent(checkpoint=final, grounding="nearest")
    old = DiffusionPolicy(named_config("tiny", "language")).save_pretrained(tmp_path / "old", {"step": 1})
    with pytest.raises(CheckpointError, match="no training sentences"):
        LCBCAgent(checkpoint=old, grounding="nearest-task")
