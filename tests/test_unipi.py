"""UniPi: the video model (shapes, conditioning, guidance, checkpoints), the inverse dynamics
model, their trainer (learning, exact resume), and the agent (open-loop plans, when it
replans, batching, its errors)."""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from test_policy import write_dataset  # noqa: E402

from susie_bench.agents.unipi import UniPiAgent  # noqa: E402
from susie_bench.cli import main as cli  # noqa: E402
from susie_bench.data.torch_dataset import VideoClips, transition_pairs  # noqa: E402
from susie_bench.models.checkpoint import CheckpointError  # noqa: E402
from susie_bench.models.inverse_dynamics import InverseDynamicsModel  # noqa: E402
from susie_bench.models.inverse_dynamics import named_config as dynamics_config  # noqa: E402
from susie_bench.models.video import VideoConfig, VideoModel, named_config  # noqa: E402
from susie_bench import text_encoder  # noqa: E402
from susie_bench.training import unipi as trainer  # noqa: E402

SIZE = 16  # the tiny configs' image side
FRAMES = 4  # the tiny video config's clip length


def fake_sentences(sentences):
    """Sentence embeddings without MiniLM, from each sentence's hash."""
    def vector(sentence: str) -> np.ndarray:
        seed = int.from_bytes(hashlib.sha256(sentence.encode()).digest()[:4], "little")
        return np.random.default_rng(seed).normal(size=384).astype(np.float32)

    return np.stack([vector(s) for s in sentences])


@pytest.fixture(autouse=True)
def no_minilm(tmp_path, monkeypatch):
    monkeypatch.setenv("SUSIE_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(text_encoder, "_encode", fake_sentences)


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("unipi_data"))


def clip_batch(n: int = 3, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"video": torch.randint(0, 256, (n, FRAMES, 3, SIZE, SIZE), dtype=torch.uint8, generator=g),
            "lang_emb": torch.randn(n, 384, generator=g)}


def generators(n: int, seed: int = 0) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(seed + k) for k in range(n)]


def train_args(data: Path, out: Path, kind: str = "video", **overrides) -> trainer.TrainArgs:
    settings = dict(kind=kind, data=str(data), out=str(out), config="tiny", steps=6, num_workers=0,
                    checkpoint_minutes=0.0, log_every=1, val_batches=1, progress=False, samples=False, command=["test"])
    return trainer.TrainArgs(**{**settings, **overrides})


# -- the video model ------------------------------------------------------------------------------
def test_clips_have_the_configs_shape_and_depend_on_frame_and_text():
    torch.manual_seed(0)
    model = VideoModel(named_config("tiny")).eval()
    batch = clip_batch()
    now, text = batch["video"][:, 0], batch["lang_emb"]
    clips = model.sample(now, text, generators(3), text_guidance=1.0)
    assert clips.dtype == torch.uint8 and tuple(clips.shape) == (3, FRAMES, 3, SIZE, SIZE)
    assert torch.equal(clips, model.sample(now, text, generators(3), text_guidance=1.0))  # DDIM: deterministic
    # The conditioning reaches the prediction: another frame, another instruction, guidance.
    x = torch.randn(3, model.config.sample_channels, FRAMES, SIZE // 2, SIZE // 2)
    t = torch.full((3,), 500)
    condition = model._fold(now)
    base = model.predict(x, t, condition, text)
    assert (model.predict(x, t, model._fold(now.flip(-1)), text) - base).abs().max() > 1e-3
    assert (model.predict(x, t, condition, torch.randn(3, 384)) - base).abs().max() > 1e-4
    guided = model.guided(x, t, condition, text, 3.0)
    unconditioned = model.predict(x, t, condition, torch.zeros_like(text))
    torch.testing.assert_close(guided, unconditioned + 3.0 * (base - unconditioned), atol=1e-5, rtol=1e-4)


def test_each_clip_draws_its_noise_from_its_own_generator():
    torch.manual_seed(0)
    model = VideoModel(named_config("tiny")).eval()
    batch = clip_batch(3)
    together = model.sample(batch["video"][:, 0], batch["lang_emb"], generators(3))
    alone = model.sample(batch["video"][1:2, 0], batch["lang_emb"][1:2], generators(1, seed=1))
    assert (together[1].int() - alone[0].int()).abs().max() <= 1  # a batched convolution may round a pixel


def test_a_few_training_steps_lower_the_video_loss():
    torch.manual_seed(0)
    model = VideoModel(named_config("tiny"))
    batch = clip_batch(4)
    optimizer = torch.optim.AdamW(model.parameters(), lr=2e-3)

    def loss_now() -> float:
        with torch.no_grad():
            return float(model.compute_loss(batch, torch.Generator().manual_seed(123), augment=False)[0])

    before = loss_now()
    for step in range(15):
        loss, _ = model.compute_loss(batch, torch.Generator().manual_seed(step), augment=False)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
    assert loss_now() < 0.7 * before


def test_video_round_trip_and_clear_errors(tmp_path):
    torch.manual_seed(0)
    model = VideoModel(named_config("tiny")).eval()
    batch = clip_batch(2)
    path = model.save_pretrained(tmp_path / "video", {"step": 7})
    loaded = VideoModel.from_pretrained(path)
    assert loaded.config == model.config and loaded.meta == {"step": 7}
    assert torch.equal(loaded.sample(batch["video"][:, 0], batch["lang_emb"], generators(2)),
                       model.sample(batch["video"][:, 0], batch["lang_emb"], generators(2)))
    from susie_bench.models.export import export_model_dir

    exported = VideoModel.from_pretrained(export_model_dir(path, tmp_path / "shipped"))  # fp16 on disk
    assert exported.meta["exported_dtype"] == "float16" and next(exported.parameters()).dtype == torch.float32
    with pytest.raises(CheckpointError, match="no such model directory"):
        VideoModel.from_pretrained(tmp_path / "nowhere")
    dynamics = InverseDynamicsModel(dynamics_config("tiny")).save_pretrained(tmp_path / "dynamics", {})
    with pytest.raises(CheckpointError, match="holds a 'inverse_dynamics' model, expected 'video_model'"):
        VideoModel.from_pretrained(dynamics)
    with pytest.raises(ValueError, match="image_size=16"):
        model.sample(torch.zeros(1, 3, 32, 32, dtype=torch.uint8), torch.zeros(1, 384))
    with pytest.raises(ValueError, match="divisible by 2"):
        VideoConfig(**{**named_config("tiny").to_dict(), "image_size": 18})


# -- the inverse dynamics model -----------------------------------------------------------------------
def test_inverse_dynamics_learns_the_action_between_two_frames(tmp_path):
    torch.manual_seed(0)
    model = InverseDynamicsModel(dynamics_config("tiny"))
    g = torch.Generator().manual_seed(0)
    now = torch.randint(0, 256, (8, 3, SIZE, SIZE), dtype=torch.uint8, generator=g)
    after = torch.randint(0, 256, (8, 3, SIZE, SIZE), dtype=torch.uint8, generator=g)
    batch = {"rgb_static": now, "goal_rgb_static": after, "actions": torch.rand(8, 1, 7, generator=g) * 2 - 1,
             "goal_offset": torch.tensor([1] * 7 + [0])}
    assert torch.equal(model.predict(now, after), model.predict(now, after))
    assert (model.predict(now, after) - model.predict(after, now)).abs().max() > 1e-4  # the order matters
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)

    def loss_now(batch) -> float:
        with torch.no_grad():
            return float(model.compute_loss(batch, augment=False)[0])

    before = loss_now(batch)
    for _ in range(30):
        loss, metrics = model.compute_loss(batch, augment=False)
        loss.backward()
        optimizer.step()
        optimizer.zero_grad()
    assert loss_now(batch) < before - 0.5 and set(metrics) == {"loss", "mse", "nll"}
    # the last sample (no successor frame) is out of the loss
    changed = {**batch, "actions": batch["actions"].clone()}
    changed["actions"][7] = 5.0
    assert loss_now(changed) == loss_now(batch)
    path = model.eval().save_pretrained(tmp_path / "dynamics", {})
    assert torch.equal(InverseDynamicsModel.from_pretrained(path).predict(now, after), model.predict(now, after))


def test_inverse_dynamics_mean_learns_by_squared_error_whatever_its_deviation():
    """The mean's and the features' gradients are the squared error's alone: a model unsure of
    itself (large sigma) still learns at full speed, and the deviation learns from the
    likelihood without shaping the features."""
    g = torch.Generator().manual_seed(1)
    batch = {"rgb_static": torch.randint(0, 256, (6, 3, SIZE, SIZE), dtype=torch.uint8, generator=g),
             "goal_rgb_static": torch.randint(0, 256, (6, 3, SIZE, SIZE), dtype=torch.uint8, generator=g),
             "actions": torch.rand(6, 1, 7, generator=g) * 2 - 1, "goal_offset": torch.ones(6, dtype=torch.long)}
    gradients = []
    for log_std_bias in (-3.0, 0.5):
        torch.manual_seed(0)
        model = InverseDynamicsModel(dynamics_config("tiny"))
        with torch.no_grad():
            model.head.bias[7:] = log_std_bias
        loss, metrics = model.compute_loss(batch, augment=False)
        loss.backward()
        gradients.append((torch.cat([model.head.weight.grad[:7].flatten(),
                                     *(p.grad.flatten() for p in model.encoder.parameters())]),
                          model.head.weight.grad[7:].clone()))
        mean, _ = model.distribution(batch["rgb_static"], batch["goal_rgb_static"])
        assert metrics["mse"] == pytest.approx(float((mean - batch["actions"][:, 0]).square().mean().detach()), rel=1e-5)
    (mean_a, std_a), (mean_b, std_b) = gradients
    torch.testing.assert_close(mean_a, mean_b)  # the same mean and encoder gradients under either sigma
    assert (std_a - std_b).abs().max() > 1e-3 and std_a.abs().max() > 0  # sigma learns, from its own term


def test_datasets_give_clips_and_transitions(data):
    clips = VideoClips(data, frames=FRAMES, image_size=SIZE)
    sample = clips[(len(clips) - 1, 0)]  # the window's last frame: padded by repeating it
    assert tuple(sample["video"].shape) == (FRAMES, 3, SIZE, SIZE) and sample["instruction"]
    assert all(torch.equal(frame, sample["video"][0]) for frame in sample["video"])
    assert torch.equal(clips[(0, 0)]["video"][1], clips[(1, 0)]["video"][0])  # frame t+1 is the next sample's t
    pairs = transition_pairs(data, image_size=SIZE)
    assert len(pairs) == 24 and len(clips) == 22  # every frame; the labelled windows' frames
    assert pairs[(0, 0)]["goal_offset"] == 1 and pairs[(11, 0)]["goal_offset"] == 0  # a recording's end
    assert torch.equal(pairs[(0, 0)]["goal_rgb_static"], pairs[(1, 0)]["rgb_static"])


# -- the trainer -----------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["video", "inverse-dynamics"])
def test_training_writes_checkpoints_and_a_killed_run_resumes_to_the_same_weights(kind, data, tmp_path, train_killed_after_checkpoint):
    uninterrupted = trainer.main(train_args(data, tmp_path / "a", kind=kind))
    assert (tmp_path / "a" / "loss.png").is_file() and (tmp_path / "a" / "checkpoints" / "LATEST").is_file()
    train_killed_after_checkpoint(trainer, train_args(data, tmp_path / "b", kind=kind), step=3)
    resumed = trainer.main(train_args(data, tmp_path / "b", kind=kind, resume=True))
    model_class = VideoModel if kind == "video" else InverseDynamicsModel
    a, b = model_class.from_pretrained(uninterrupted), model_class.from_pretrained(resumed)
    assert a.meta["step"] == b.meta["step"] == 6
    assert all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), b.state_dict().values()))
    rows = [(tmp_path / run / "metrics.csv").read_text().count("\n") for run in ("a", "b")]
    assert rows[0] == rows[1]
    with pytest.raises(trainer.TrainingError, match="other settings"):
        trainer.main(train_args(data, tmp_path / "b", kind=kind, steps=7, resume=True))


def test_train_command_and_the_video_sample_picture(data, tmp_path, capsys):
    out = tmp_path / "video"
    assert cli(["train", "video", "--data", str(data), "--out", str(out), "--config", "tiny", "--steps", "2",
                "--num-workers", "0", "--no-progress"]) == 0
    assert capsys.readouterr().out.strip() == f"model: {out / 'checkpoints' / '0000002' / 'model'}"
    assert (out / "samples.png").is_file()
    assert cli(["train", "inverse-dynamics", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "d"),
                "--config", "tiny", "--no-progress"]) == 2


# -- the agent ------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("unipi")
    torch.manual_seed(0)
    video = VideoModel(named_config("tiny"))
    dynamics = InverseDynamicsModel(dynamics_config("tiny"))
    for p in dynamics.parameters():  # the frames must matter to the actions
        torch.nn.init.normal_(p, std=0.3)
    return {"video": str(video.save_pretrained(root / "video", {})),
            "inverse_dynamics": str(dynamics.save_pretrained(root / "dynamics", {}))}


def fake_obs(seed: int) -> dict[str, np.ndarray]:
    return {"rgb_static": np.random.default_rng(seed).integers(0, 256, (200, 200, 3), dtype=np.uint8)}


class SampleSpy:
    """Records the batch size of every video sampler call."""

    def __init__(self, agent: UniPiAgent, monkeypatch):
        self.sizes: list[int] = []
        sample = agent.video_model.sample

        def spy(images, *args, **kwargs):
            self.sizes.append(len(images))
            return sample(images, *args, **kwargs)

        monkeypatch.setattr(agent.video_model, "sample", spy)


def test_plans_run_open_loop_and_are_remade_when_used_up_or_at_a_new_instruction(checkpoints, monkeypatch):
    agent = UniPiAgent(**checkpoints)
    spy = SampleSpy(agent, monkeypatch)
    agent.seed(3)
    agent.reset("open the drawer")
    made, actions = [], []
    for t in range(8):
        actions.append(agent.act(fake_obs(t)))
        if agent.new_plan() is not None:
            made.append(t)
    agent.reset("turn on the led")  # a new instruction: a new plan at once
    for t in range(8, 12):
        agent.act(fake_obs(t))
        if agent.new_plan() is not None:
            made.append(t)
    assert made == [0, 3, 6, 8, 11] and spy.sizes == [1] * 5  # H - 1 = 3 actions per plan
    actions = np.stack(actions)
    assert actions.dtype == np.float32 and actions.shape == (8, 7) and set(np.unique(actions[:, 6])) <= {-1.0, 1.0}
    assert np.abs(actions).max() <= 1.0 and not np.allclose(actions[0], actions[1])
    assert agent.new_plan().shape == (FRAMES, SIZE, SIZE, 3) and agent.new_plan().dtype == np.uint8
    # the plan's actions are the inverse dynamics' means between consecutive generated frames
    fresh = UniPiAgent(**checkpoints)
    fresh.seed(3)
    fresh.reset("open the drawer")
    first = fresh.act(fake_obs(0))
    clip = torch.from_numpy(fresh.new_plan()).permute(0, 3, 1, 2)
    expected = fresh.dynamics_model.predict(clip[:-1], clip[1:]).numpy()
    expected[:, 6] = np.where(expected[:, 6] > 0, 1.0, -1.0)
    np.testing.assert_allclose(first, np.clip(expected[0], -1, 1), atol=1e-5)
    np.testing.assert_allclose(np.stack([first, fresh.act(fake_obs(1)), fresh.act(fake_obs(2))]),
                               np.clip(expected, -1, 1), atol=1e-5)
    short = UniPiAgent(**checkpoints, horizon=1)
    short.reset("open the drawer")
    assert [t for t in range(3) if short.act(fake_obs(t)) is not None and short.new_plan() is not None] == [0, 1, 2]


def test_act_batch_equals_act_per_slot_to_the_bit_with_one_sampler_call_per_plan(checkpoints, monkeypatch):
    instructions = ["open the drawer", "push the block left", "turn on the led"]
    starts = [0, 0, 2]  # slot 2's instruction starts later, so its plans come at other steps
    batched = UniPiAgent(**checkpoints)
    spy = SampleSpy(batched, monkeypatch)
    for slot in range(3):
        batched.seed(10 + slot, slot=slot)
    together, plans = {}, {}
    for t in range(8):
        slots = [s for s in range(3) if t >= starts[s]]
        for s in slots:
            if t == starts[s]:
                batched.reset(instructions[s], slot=s)
        for s, action in zip(slots, batched.act_batch([fake_obs(100 * s + t) for s in slots], slots)):
            together[s, t] = action
            if batched.new_plan(s) is not None:
                plans[s, t] = batched.new_plan(s)
    assert spy.sizes == [1] * 8 and sorted(plans) == [(0, 0), (0, 3), (0, 6), (1, 0), (1, 3), (1, 6),
                                                             (2, 2), (2, 5)]
    assert np.abs(plans[0, 0].astype(int) - plans[1, 0].astype(int)).max() > 50  # other seeds, other clips
    for s in range(3):
        alone = UniPiAgent(**checkpoints)
        alone.seed(10 + s)
        alone.reset(instructions[s])
        for t in range(starts[s], 8):
            # the same noise per slot, and the same rounding whatever else is in the batch
            np.testing.assert_array_equal(alone.act(fake_obs(100 * s + t)), together[s, t])
            if (s, t) in plans:
                np.testing.assert_array_equal(alone.new_plan(), plans[s, t])


def test_missing_checkpoints_are_named_with_the_command_that_makes_them(checkpoints, tmp_path, monkeypatch):
    from susie_bench.agents import policy_agent

    monkeypatch.setattr(policy_agent, "SHIPPED_CHECKPOINTS", "no-checkpoints-here")  # as if none were shipped
    with pytest.raises(CheckpointError) as error:
        UniPiAgent()
    message = str(error.value)
    assert "video-cpu" in message and "inverse-dynamics-cpu" in message
    assert "susie-bench train video --data data/abc_d --config cpu --out runs/video-cpu" in message
    assert ("susie-bench train inverse-dynamics --data data/abc_d --config cpu --out runs/inverse-dynamics-cpu"
            in message)
    with pytest.raises(CheckpointError, match="video-cpu") as error:
        UniPiAgent(inverse_dynamics=checkpoints["inverse_dynamics"])
    assert "inverse-dynamics-cpu" not in str(error.value)
    with pytest.raises(CheckpointError, match="nowhere: no such model directory"):
        UniPiAgent(video=str(tmp_path / "nowhere"), inverse_dynamics=checkpoints["inverse_dynamics"])
    with pytest.raises(ValueError, match="horizon must be in 1 .. 3"):
        UniPiAgent(**checkpoints, horizon=4)


def test_a_run_films_each_instructions_plans_beside_the_real_frames(checkpoints, tmp_path):
    from susie_bench.evaluation import RunConfigError, evaluate

    out = tmp_path / "run"
    result = evaluate("unipi", "calvin-D", 2, ep_len=5, agent_kwargs=dict(checkpoints), out_dir=out, progress=False,
                      plans=1)
    assert [c["status"] for c in result.chains] == ["ok", "ok"]
    task = result.chains[0]["tasks"][0]
    assert sorted(p.name for p in (out / "plans").iterdir()) == [f"chain_0000_1_{task}.mp4"]  # chain 0 only
    import cv2

    video = cv2.VideoCapture(str(out / "plans" / f"chain_0000_1_{task}.mp4"))
    frames = int(video.get(cv2.CAP_PROP_FRAME_COUNT))
    width = int(video.get(cv2.CAP_PROP_FRAME_WIDTH))
    video.release()
    assert frames == 2 * FRAMES * 6 and width == 2 * 200 + 4  # plans at steps 0 and 3 of 5, 6 repeats per frame
    with pytest.raises(RunConfigError, match="makes no video plans"):
        evaluate("random", "calvin-D", 1, ep_len=2, out_dir=tmp_path / "r", progress=False, plans=1)
    with pytest.raises(RunConfigError, match="more chains than the run has"):
        evaluate("unipi", "calvin-D", 1, ep_len=2, agent_kwargs=dict(checkpoints), out_dir=tmp_path / "r2",
                 progress=False, plans=2)


def test_unipi_rows_render_beside_the_papers_two(tmp_path, capsys):
    import json

    from susie_bench.evaluation.rundir import RESULTS_FILE

    results = {"agent": {"name": "unipi", "target": "susie_bench.agents.unipi:UniPiAgent",
                         "kwargs": {"video": "/x/runs/video-cpu/checkpoints/0005000/model"}},
               "complete": True, "instructions": {"set": "eval", "sha256": "0"}, "scene": "D", "env": "calvin-D",
               "versions": {"mujoco": "3"}, "protocol": "chains", "num_chains": 25, "num_chains_scored": 25,
               "avg_seq_len": 0.6, "chain_sr": {"1": 0.4, "2": 0.12, "3": 0.04, "4": 0.04, "5": 0.0}}
    (tmp_path / "unipi").mkdir()
    (tmp_path / "unipi" / RESULTS_FILE).write_text(json.dumps(results))
    assert cli(["table", str(tmp_path / "unipi"), "--format", "markdown"]) == 0
    table = capsys.readouterr().out
    label = "unipi (video=video-cpu/checkpoints/0005000/model)"
    assert f"| {label} | ours | calvin-D | 25 | 0.40 | 0.12 | 0.04 | 0.04 | 0.00 | 0.60 |" in table
    assert "| UniPi (HiP) | paper | ABC→D | 25 | 0.08 |" in table
    assert "| UniPi (Ours) | paper | ABC→D | 25 | 0.56 |" in table
