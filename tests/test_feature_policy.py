"""The feature-policy recipe: the state encoder and its trainer, the feature caches, the policy
heads and their trainer (exact resume), and the agents that act with them."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

sys.path.insert(0, str(Path(__file__).parent))
from test_subgoal import fake_tokens  # noqa: E402

from susie_bench import text_encoder  # noqa: E402
from susie_bench.agents.feature_policy import FeatureLCBCAgent, FeatureOracleGCBCAgent  # noqa: E402
from susie_bench.cli import main as cli  # noqa: E402
from susie_bench.data import calvin_format  # noqa: E402
from susie_bench.data.calvin_dataset import CalvinDataset  # noqa: E402
from susie_bench.models.checkpoint import CheckpointError  # noqa: E402
from susie_bench.models.feature_policy import FeaturePolicy, named_config  # noqa: E402
from susie_bench.models.state_encoder import StateEncoder, encode_robot, random_shift, state_targets  # noqa: E402
from susie_bench.models.state_encoder import named_config as encoder_config  # noqa: E402
from susie_bench.models.state_encoder import target_groups  # noqa: E402
from susie_bench.training import feature_policy as head_trainer  # noqa: E402
from susie_bench.training import state_encoder as encoder_trainer  # noqa: E402
from susie_bench.training.feature_cache import feature_cache  # noqa: E402
from susie_bench.training.policy import KINDS  # noqa: E402

STATIC, GRIPPER = 32, 16  # the tiny encoder's sizes


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch thread: these networks are tiny, and on a busy 2-core machine two threads
    waiting on each other made a step of the tiny head 35x slower (224 ms against 6.4)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def fake_embed(sentences):
    """Sentence embeddings without MiniLM: a vector per sentence from its hash."""
    return np.stack([np.mean(fake_tokens([s])[0], axis=0) for s in sentences]).astype(np.float32)


def collect(root: Path, seed: int = 3) -> Path:
    """A tiny collection by the fake expert (LED on / off, every completed task labelled): 100
    training frames of scene A in two recordings, 40 validation frames of scene D."""
    from susie_bench.collection.calvin import CollectConfig, collect_split

    for split, parts, first in (("training", (("A", 100),), 0), ("validation", (("D", 40),), 1000)):
        config = CollectConfig(split=split, parts=parts, seed=seed, episode_len=50, first_index=first, coverage=1.0,
                               expert="fake_expert", static_size=STATIC, gripper_size=GRIPPER)
        collect_split(root, config, progress=False, embed_fn=fake_embed)
    return root


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return collect(tmp_path_factory.mktemp("feature_data"))


def encoder_args(data: Path, out: Path, **overrides) -> encoder_trainer.TrainArgs:
    settings = dict(data=str(data), out=str(out), config="tiny", steps=4, batch_size=4, num_workers=0,
                    checkpoint_minutes=0.0, log_every=1, progress=False, command=["test"],
                    pack_dir=str(out.parent / "packed"))
    return encoder_trainer.TrainArgs(**{**settings, **overrides})


def head_args(data: Path, encoder: Path, out: Path, kind: str = "lcbc", **overrides) -> head_trainer.TrainArgs:
    settings = dict(policy_kind=kind, data=str(data), encoder=str(encoder), out=str(out), config="tiny", steps=4,
                    batch_size=8, checkpoint_minutes=0.0, log_every=1, val_batches=1, progress=False,
                    command=["test"], feature_cache=str(out.parent / "features"),
                    pack_dir=str(out.parent / "packed"))
    return head_trainer.TrainArgs(**{**settings, **overrides})


@pytest.fixture(scope="module")
def encoder(data, tmp_path_factory) -> Path:
    return encoder_trainer.main(encoder_args(data, tmp_path_factory.mktemp("encoder") / "run"))


@pytest.fixture(scope="module")
def heads(data, encoder, tmp_path_factory) -> dict[str, Path]:
    """A trained tiny head per (kind, head), sharing one feature cache."""
    root = tmp_path_factory.mktemp("heads")
    return {f"{kind}-{head}": head_trainer.main(head_args(data, encoder, root / f"{kind}-{head}", kind, head=head))
            for kind, head in (("lcbc", "regression"), ("lcbc", "gmm"), ("gcbc", "gmm"), ("oracle-gcbc", "regression"))}


# -- the state encoder ----------------------------------------------------------------------------
def test_state_targets_encode_every_euler_angle_and_the_groups_cover_each_column_once():
    robot, scene = np.arange(15, dtype=float), np.arange(24, dtype=float) / 10
    raw, sincos = state_targets(robot, scene, "raw"), state_targets(robot, scene, "sincos")
    assert raw.shape == (39,) and sincos.shape == (51,)
    np.testing.assert_array_equal(raw, np.concatenate([robot, scene]))
    np.testing.assert_allclose(sincos[3:9], np.concatenate([np.sin(robot[3:6]), np.cos(robot[3:6])]))
    assert np.allclose(encode_robot(torch.tensor(robot)).numpy(), sincos[:18])
    for angles, dim in (("raw", 39), ("sincos", 51)):
        columns = sorted(c for cols in target_groups(angles).values() for c in cols)
        assert columns == list(range(dim))
    # The TCP's roll at +pi and -pi is the same pose: sincos gives it the same targets.
    a, b = robot.copy(), robot.copy()
    a[3], b[3] = np.pi - 1e-6, -np.pi + 1e-6
    assert np.allclose(state_targets(a, scene)[:18], state_targets(b, scene)[:18], atol=1e-5)


def test_random_shift_moves_whole_images_by_at_most_the_pad():
    images = torch.arange(2 * 3 * 8 * 8, dtype=torch.float32).view(2, 3, 8, 8)
    shifted = random_shift(images, 2, torch.Generator().manual_seed(0))
    assert shifted.shape == images.shape
    assert torch.equal(random_shift(images, 2, torch.Generator().manual_seed(0)), shifted)  # the generator's
    assert torch.equal(random_shift(images, 0), images)
    # The centre pixel came from within 2 pixels of the centre.
    centre = shifted[:, 0, 4, 4]
    assert all(float(c) in images[k, 0, 2:7, 2:7].flatten().tolist() for k, c in enumerate(centre))


@pytest.mark.parametrize("trunk", ["separate", "shared"])
def test_the_encoder_fits_the_state_of_a_few_frames(trunk):
    torch.manual_seed(0)
    model = StateEncoder(encoder_config("tiny", trunk=trunk))
    g = torch.Generator().manual_seed(0)
    batch = {"rgb_static": torch.randint(0, 256, (8, 3, STATIC, STATIC), dtype=torch.uint8, generator=g),
             "rgb_gripper": torch.randint(0, 256, (8, 3, GRIPPER, GRIPPER), dtype=torch.uint8, generator=g),
             "robot_obs": torch.randn(8, 15, generator=g), "scene_obs": torch.randn(8, 24, generator=g)}
    first = model.compute_loss(batch, augment=False)[0].detach()
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for step in range(60):
        loss, info = model.compute_loss(batch, torch.Generator().manual_seed(step), augment=False)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert info["loss"] < 0.3 * float(first) and "static_state_loss" in info
    with pytest.raises(ValueError, match=r"rgb_gripper images \(B, 3, 16, 16\)"):
        model.compute_loss({**batch, "rgb_gripper": batch["rgb_static"]})


def test_encoder_training_writes_checkpoints_statistics_and_r2(encoder, data):
    config = StateEncoder.from_pretrained(encoder).config
    assert config.target_mean is not None and len(config.target_std) == config.target_dim == 51
    meta = json.loads((encoder / "meta.json").read_text())
    assert meta["step"] == 4 and set(meta["validation_r2"]) >= {"arm xyz", "block xyz", "drawer", "static/arm xyz"}
    run = encoder.parents[2]
    rows = (run / "r2.csv").read_text().splitlines()
    assert rows[0].startswith("step,arm xyz") and len(rows) == 5  # a checkpoint at every step here
    assert (run / "metrics.csv").read_text().splitlines()[-1].split(",")[4]  # validation loss
    assert encoder_trainer.encoder_model_dir(run) == encoder  # the run directory names its newest model


def test_a_killed_encoder_run_resumes_to_the_same_weights(data, tmp_path, train_killed_after_checkpoint):
    uninterrupted = encoder_trainer.main(encoder_args(data, tmp_path / "a", steps=3))
    train_killed_after_checkpoint(encoder_trainer, encoder_args(data, tmp_path / "b", steps=3), step=2)
    resumed = encoder_trainer.main(encoder_args(data, tmp_path / "b", steps=3, resume=True))
    a, b = load_file(uninterrupted / "model.safetensors"), load_file(resumed / "model.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert (tmp_path / "a" / "r2.csv").read_text() == (tmp_path / "b" / "r2.csv").read_text()
    with pytest.raises(encoder_trainer.TrainingError, match="other settings.*angles"):
        encoder_trainer.main(encoder_args(data, tmp_path / "b", steps=3, resume=True, angles="raw"))


# -- feature caches -------------------------------------------------------------------------------
def test_the_feature_cache_is_reused_and_rebuilt_when_the_data_or_encoder_changes(data, encoder, tmp_path):
    kwargs = dict(cache_root=tmp_path / "features", pack_dir=tmp_path / "packed")
    built = feature_cache(encoder, data, "training", **kwargs)
    ds = CalvinDataset(data, "training")
    assert built.rebuilt and len(built) == len(ds) == 100 and built.static.dtype == np.float16
    np.testing.assert_array_equal(built.frame_ids, ds.frame_ids)
    # The cached features are the encoder's, frame by frame.
    model = StateEncoder.from_pretrained(encoder)
    frame = ds.frame(int(ds.frame_ids[7]), ("rgb_static", "rgb_gripper"))
    with torch.no_grad():
        fs, fg = model.features(torch.from_numpy(frame["rgb_static"]).permute(2, 0, 1)[None],
                                torch.from_numpy(frame["rgb_gripper"]).permute(2, 0, 1)[None])
    np.testing.assert_allclose(built.static[7], fs[0].numpy(), atol=2e-3)
    np.testing.assert_allclose(built.gripper[7], fg[0].numpy(), atol=2e-3)
    again = feature_cache(encoder, data, "training", **kwargs)
    assert not again.rebuilt and again.path == built.path and np.array_equal(again.static, built.static)
    # Other data at the same place (a new collection): rebuilt in place.
    changed = shutil.copytree(data, tmp_path / "data")
    shutil.rmtree(changed / "training")
    from susie_bench.collection.calvin import CollectConfig, collect_split

    collect_split(changed, CollectConfig(split="training", parts=(("A", 60),), seed=9, episode_len=30, coverage=1.0,
                                         expert="fake_expert", static_size=STATIC, gripper_size=GRIPPER),
                  progress=False, embed_fn=fake_embed)
    first = feature_cache(encoder, changed, "training", **kwargs)
    assert first.rebuilt and len(first) == 60
    assert not feature_cache(encoder, changed, "training", **kwargs).rebuilt
    (changed / "training" / calvin_format.LANG_DIR / calvin_format.LANG_FILE).unlink()  # a new fingerprint
    assert feature_cache(encoder, changed, "training", **kwargs).rebuilt
    # Another encoder: a cache of its own.
    other = StateEncoder(StateEncoder.from_pretrained(encoder).config).save_pretrained(tmp_path / "other", {})
    theirs = feature_cache(other, data, "training", **kwargs)
    assert theirs.rebuilt and theirs.path != built.path


# -- policy heads ---------------------------------------------------------------------------------
@pytest.mark.parametrize("head", ["regression", "gmm"])
def test_each_head_fits_a_few_chunks(head):
    torch.manual_seed(0)
    model = FeaturePolicy(named_config("tiny", "language", head=head, static_dim=8, gripper_dim=8, width=64,
                                       dropout=0.0))
    g = torch.Generator().manual_seed(1)
    actions = torch.rand(16, 4, 7, generator=g) * 1.6 - 0.8
    actions[..., 6] = torch.where(actions[..., 6] > 0, 1.0, -1.0)
    batch = {"static": torch.randn(16, 8, generator=g), "gripper": torch.randn(16, 8, generator=g),
             "robot_obs": torch.randn(16, 15, generator=g), "cond": torch.randn(16, 384, generator=g),
             "actions": actions}
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for step in range(300):
        loss, _ = model.compute_loss(batch, torch.Generator().manual_seed(step))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    model.eval()
    chunks = model.sample(batch)
    assert chunks.shape == (16, 4, 7)
    assert float((chunks[..., :6] - actions[..., :6]).abs().mean()) < 0.1
    assert torch.equal(chunks[..., 6] > 0, actions[..., 6] > 0)
    drawn = model.sample(batch, [torch.Generator().manual_seed(k) for k in range(16)])
    assert torch.equal(drawn, model.sample(batch, [torch.Generator().manual_seed(k) for k in range(16)]))
    assert torch.equal(drawn, chunks) == (head == "regression")  # only the mixture samples
    if head == "gmm":  # the temperature scales each draw's deviation from its component's mean
        at = {t: model.sample(batch, [torch.Generator().manual_seed(k) for k in range(16)], temperature=t)
              for t in (0.0, 1.0, 2.0)}
        torch.testing.assert_close(at[2.0] - at[0.0], 2 * (at[1.0] - at[0.0]))


def test_samples_follow_the_policy_kinds(data, encoder, tmp_path):
    cache = feature_cache(encoder, data, "training", cache_root=tmp_path / "f", pack_dir=tmp_path / "p")
    ds = CalvinDataset(data, "training")
    lcbc = head_trainer.FeatureSamples(cache, ds, KINDS["lcbc"], horizon=4)
    in_windows = {f for a in ds.annotations for f in range(a.start, a.end + 1)}
    assert len(lcbc) == sum(a.end - a.start + 1 for a in ds.annotations) > 0
    for index in range(0, len(lcbc), 7):
        sample = lcbc[(index, index)]
        row = int(lcbc.rows[index])
        assert int(ds.frame_ids[row]) in in_windows
        a = int(lcbc.annotation[index])
        assert torch.equal(sample["cond"], torch.from_numpy(ds.annotations[a].embedding))
        assert torch.equal(sample["static"], torch.from_numpy(cache.static[row]).float())
    gcbc = head_trainer.FeatureSamples(cache, ds, KINDS["oracle-gcbc"], horizon=4)
    assert len(gcbc) == len(ds)
    last = len(ds) - 1  # a recording's last frame: its chunk repeats its action, its goal is itself
    sample = gcbc[(last, 5)]
    assert torch.equal(sample["actions"], torch.from_numpy(cache.rel_actions[[last] * 4]))
    assert torch.equal(sample["cond"], torch.from_numpy(cache.static[last]).float())
    goals = {tuple(gcbc[(10, s)]["cond"][:3].tolist()) for s in range(30)}
    assert len(goals) > 5 and gcbc[(10, 3)]["cond"].equal(gcbc[(10, 3)]["cond"])  # drawn from the seed


def test_head_training_records_its_encoder_and_validation(heads, encoder):
    for name, final in heads.items():
        meta = json.loads((final / "meta.json").read_text())
        assert meta["step"] == 4 and meta["encoder"]["path"] == str(encoder.resolve())
        assert set(meta["validation_actions"]) == {"l1", "gripper_accuracy"}
        config = FeaturePolicy.from_pretrained(final).config
        assert config.encoder_digest == StateEncoder.from_pretrained(encoder).digest()
        assert config.head == name.rsplit("-", 1)[1] and config.proprio_mean is not None
        assert (final.parents[2] / "metrics.csv").read_text().splitlines()[-1].split(",")[4]


def test_a_killed_head_run_resumes_to_the_same_weights(data, encoder, tmp_path, train_killed_after_checkpoint):
    args = dict(kind="gcbc", head="gmm", steps=5)
    uninterrupted = head_trainer.main(head_args(data, encoder, tmp_path / "a", **args))
    train_killed_after_checkpoint(head_trainer, head_args(data, encoder, tmp_path / "b", **args), step=3)
    resumed = head_trainer.main(head_args(data, encoder, tmp_path / "b", resume=True, **args))
    a, b = load_file(uninterrupted / "model.safetensors"), load_file(resumed / "model.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(head_trainer.TrainingError, match="other settings.*head"):
        head_trainer.main(head_args(data, encoder, tmp_path / "b", resume=True, **{**args, "head": "regression"}))
    with pytest.raises(head_trainer.TrainingError, match="--paraphrases"):
        head_trainer.main(head_args(data, encoder, tmp_path / "c", kind="gcbc", paraphrases=True))


def test_train_commands(data, encoder, tmp_path, capsys):
    assert cli(["train", "state-encoder", "--data", str(data), "--config", "tiny", "--steps", "1", "--batch-size", "2",
                "--num-workers", "0", "--pack-dir", str(tmp_path / "packed"), "--out", str(tmp_path / "enc"),
                "--no-progress"]) == 0
    assert "model:" in capsys.readouterr().out
    assert cli(["train", "feature-policy", "lcbc", "--encoder", str(tmp_path / "enc"), "--data", str(data),
                "--config", "tiny", "--steps", "1", "--batch-size", "2", "--head", "gmm", "--paraphrases",
                "--feature-cache", str(tmp_path / "features"), "--pack-dir", str(tmp_path / "packed"),
                "--out", str(tmp_path / "head"), "--no-progress"]) == 0
    assert "model:" in capsys.readouterr().out
    assert cli(["train", "feature-policy", "gcbc", "--encoder", str(tmp_path / "missing"), "--data", str(data),
                "--config", "tiny", "--out", str(tmp_path / "h2"), "--no-progress"]) == 2
    assert "missing: neither a state encoder" in capsys.readouterr().err


# -- agents ---------------------------------------------------------------------------------------
@pytest.fixture
def no_minilm(tmp_path, monkeypatch):
    monkeypatch.setenv("SUSIE_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(text_encoder, "_encode_tokens", fake_tokens)
    monkeypatch.setattr("susie_bench.agents.grounding.embed", fake_embed)


def fake_obs(seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"rgb_static": rng.integers(0, 256, (200, 200, 3), dtype=np.uint8),
            "rgb_gripper": rng.integers(0, 256, (84, 84, 3), dtype=np.uint8), "robot_obs": rng.normal(size=15)}


def test_a_sampling_agents_actions_do_not_depend_on_its_batch(heads, no_minilm):
    """As for the diffusion-policy agents: a chain's actions are the same alone or beside
    others, to the bit; a GMM head samples by default, from each chain's own generator."""
    texts = ["turn on the led light", "turn off the led light", "push the button", "press the button"]
    batched = FeatureLCBCAgent(policy=heads["lcbc-gmm"])
    assert not batched.deterministic and FeatureLCBCAgent(policy=heads["lcbc-regression"]).deterministic
    for slot, text in enumerate(texts):
        batched.seed(10 + slot, slot=slot)
        batched.reset(text, slot=slot)
    together = [batched.act_batch([fake_obs(t * 10 + s) for s in range(n)], list(range(n)))
                for t, n in enumerate([2, 4, 4, 2])]
    for slot in range(2):
        alone = FeatureLCBCAgent(policy=heads["lcbc-gmm"])
        alone.seed(10 + slot)
        alone.reset(texts[slot])
        for t in range(4):
            np.testing.assert_array_equal(alone.act(fake_obs(t * 10 + slot)), together[t][slot])
    assert set(np.unique(np.concatenate(together)[:, 6])) <= {-1.0, 1.0}
    # deterministic=true: the most probable component's mean, whatever the seed.
    runs = []
    for seed in (1, 2):
        fixed = FeatureLCBCAgent(policy=heads["lcbc-gmm"], deterministic=True)
        fixed.seed(seed)
        fixed.reset(texts[0])
        runs.append([fixed.act(fake_obs(t)) for t in range(3)])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_agents_name_their_checkpoints_and_refuse_the_wrong_ones(heads, encoder, tmp_path, no_minilm):
    with pytest.raises(CheckpointError, match="needs policy=DIR"):
        FeatureLCBCAgent()
    assert FeatureLCBCAgent.model_dirs(policy=heads["lcbc-gmm"]) == {"policy": heads["lcbc-gmm"], "encoder": encoder}
    with pytest.raises(CheckpointError, match="needs 'language'"):
        FeatureLCBCAgent(policy=heads["gcbc-gmm"])
    other = StateEncoder(StateEncoder.from_pretrained(encoder).config).save_pretrained(tmp_path / "other", {})
    with pytest.raises(CheckpointError, match="features of another encoder"):
        FeatureLCBCAgent(policy=heads["lcbc-gmm"], encoder=other)
    # An fp16 copy of the encoder is the same encoder.
    assert cli(["export", str(encoder), str(tmp_path / "fp16")]) == 0
    FeatureLCBCAgent(policy=heads["lcbc-gmm"], encoder=tmp_path / "fp16")
    moved = shutil.copytree(heads["lcbc-gmm"], tmp_path / "moved")
    meta = json.loads((moved / "meta.json").read_text())
    meta["encoder"]["path"] = str(tmp_path / "gone")
    (moved / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="gone, is missing; pass encoder=DIR"):
        FeatureLCBCAgent(policy=moved)


def test_each_agent_runs_a_chain_through_the_harness(heads, tmp_path, no_minilm):
    from susie_bench.evaluation import evaluate
    from susie_bench.models.subgoal import SubgoalModel
    from susie_bench.models.subgoal import named_config as subgoal_config

    subgoal = SubgoalModel.from_config(subgoal_config("tiny"), embed_tokens=fake_tokens).save_pretrained(
        tmp_path / "subgoal", {})
    runs = {"feature-lcbc": {"policy": str(heads["lcbc-regression"])},
            "feature-oracle-gcbc": {"policy": str(heads["oracle-gcbc-regression"])},
            "feature-susie": {"policy": str(heads["gcbc-gmm"]), "subgoal": str(subgoal), "steps": 2}}
    for agent, kwargs in runs.items():
        result = evaluate(agent, "calvin-D", 1, ep_len=4, agent_kwargs=kwargs, out_dir=tmp_path / agent,
                          progress=False)
        assert len(result.chains) == 1 and result.chains[0]["status"] != "agent_error", agent
        assert set(result.results["agent_checkpoints"]) >= {"policy", "encoder"}
    assert FeatureOracleGCBCAgent.obs_mode == "rgb"


def test_images_left_in_the_frame_files_give_the_same_encoder_and_features(data, encoder, tmp_path):
    from safetensors.torch import load_file

    from susie_bench.training.feature_cache import feature_cache

    small = encoder_trainer.main(encoder_args(data, tmp_path / "enc", pack_images=False,
                                              pack_dir=str(tmp_path / "small")))
    assert json.loads((tmp_path / "small" / "training" / "meta.json").read_text())["keys"] == [
        "rel_actions", "robot_obs", "scene_obs"]
    a, b = load_file(encoder / "model.safetensors"), load_file(small / "model.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)
    packed = feature_cache(encoder, data, cache_root=tmp_path / "c1", pack_dir=tmp_path / "full")
    files = feature_cache(encoder, data, cache_root=tmp_path / "c2", pack_dir=tmp_path / "small", pack_images=False)
    np.testing.assert_array_equal(packed.static, files.static)
    np.testing.assert_array_equal(packed.gripper, files.gripper)
