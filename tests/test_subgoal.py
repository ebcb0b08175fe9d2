"""SuSIE's subgoal model: guidance, conditioning dropout, learning, checkpoints, the
InstructPix2Pix init, the pair dataset, and the trainer (exact resume, bad input, the CLI)."""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from test_policy import write_dataset  # noqa: E402

from susie_bench.cli import main as cli  # noqa: E402
from susie_bench.models.checkpoint import CheckpointError  # noqa: E402
from susie_bench.models.subgoal import SubgoalConfig, SubgoalModel, guide, named_config  # noqa: E402
from susie_bench import text_encoder  # noqa: E402
from susie_bench.training import subgoal as trainer  # noqa: E402

SIZE = 32  # the tiny config's image side


def fake_tokens(sentences):
    """Token embeddings without MiniLM: [CLS], one vector per word (from its hash), [SEP]."""
    def vector(word: str) -> np.ndarray:
        seed = int.from_bytes(hashlib.sha256(word.encode()).digest()[:4], "little")
        return np.random.default_rng(seed).normal(size=384).astype(np.float32)

    return [np.stack([vector("[CLS]"), *(vector(w) for w in s.split()), vector("[SEP]")]) for s in sentences]


@pytest.fixture(autouse=True)
def no_minilm(tmp_path, monkeypatch):
    """Every model here encodes text with :func:`fake_tokens` (through embed_tokens's cache)."""
    monkeypatch.setenv("SUSIE_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(text_encoder, "_encode_tokens", fake_tokens)


def tiny_model(seed: int = 0, **overrides) -> SubgoalModel:
    torch.manual_seed(seed)
    return SubgoalModel.from_config(replace(named_config("tiny"), **overrides))


def images(n: int, seed: int = 0) -> torch.Tensor:
    return torch.randint(0, 256, (n, 3, SIZE, SIZE), dtype=torch.uint8, generator=torch.Generator().manual_seed(seed))


def generators(*seeds: int) -> list[torch.Generator]:
    return [torch.Generator().manual_seed(s) for s in seeds]


class UNetSpy:
    """Records every UNet call's inputs (the model's own forward is kept)."""

    def __init__(self, model: SubgoalModel, monkeypatch):
        self.calls: list[dict] = []
        unet = model.unet
        forward = unet.forward

        def spy(sample, timestep, encoder_hidden_states=None, encoder_attention_mask=None, **kwargs):
            self.calls.append({"sample": sample.clone(), "text": encoder_hidden_states.clone(),
                               "mask": None if encoder_attention_mask is None else encoder_attention_mask.clone()})
            return forward(sample, timestep, encoder_hidden_states=encoder_hidden_states,
                           encoder_attention_mask=encoder_attention_mask, **kwargs)

        monkeypatch.setattr(unet, "forward", spy)


# -- guidance -------------------------------------------------------------------------------------
def test_guidance_algebra():
    g = torch.Generator().manual_seed(0)
    text, image, uncond = (torch.randn(2, 4, 3, 3, generator=g) for _ in range(3))
    torch.testing.assert_close(guide(text, image, uncond, 1.0, 1.0), text)  # both 1: the full branch
    torch.testing.assert_close(guide(text, image, uncond, 0.0, 1.0), image)
    torch.testing.assert_close(guide(text, image, uncond, 0.0, 0.0), uncond)
    torch.testing.assert_close(guide(text, image, uncond, 7.5, 1.5),
                               uncond + 7.5 * (text - image) + 1.5 * (image - uncond))
    other = torch.randn(2, 4, 3, 3, generator=g)  # text weight 0: the text branch has no say
    torch.testing.assert_close(guide(other, image, uncond, 0.0, 2.5), guide(text, image, uncond, 0.0, 2.5))


def test_the_three_branches_run_as_one_batch(monkeypatch):
    model = tiny_model().eval()
    spy = UNetSpy(model, monkeypatch)
    out = model.sample(images(2), ["open the drawer", "push the block left"], generators(1, 2), 3, 7.5, 1.5)
    assert out.shape == (2, 3, SIZE, SIZE) and out.dtype == torch.uint8
    assert len(spy.calls) == 3  # one UNet call per DDIM step
    null, null_mask = model.null_text()
    for call in spy.calls:
        sample, text = call["sample"], call["text"]
        assert sample.shape[0] == 6  # (text + image, image only, neither) x 2
        noisy, condition = sample.chunk(2, dim=1)
        torch.testing.assert_close(noisy[:2], noisy[2:4]) and torch.testing.assert_close(noisy[:2], noisy[4:])
        torch.testing.assert_close(condition[:2], condition[2:4])
        assert float(condition[:2].abs().sum()) > 0 and float(condition[4:].abs().sum()) == 0  # null image = zeros
        assert not torch.equal(text[0], null) and all(torch.equal(t, null) for t in text[2:])  # null text
        assert call["mask"] is not None and torch.equal(call["mask"][2], null_mask)
    spy.calls.clear()
    model.sample(images(2), ["open the drawer", "push the block left"], generators(1, 2), 3, 1.0, 1.0)
    assert [c["sample"].shape[0] for c in spy.calls] == [2, 2, 2]  # weights 1, 1: the full branch alone
    spy.calls.clear()
    model.sample(images(2), ["open the drawer", "push the block left"], generators(1, 2), 3, 2.0, 1.0)
    assert [c["sample"].shape[0] for c in spy.calls] == [4, 4, 4]  # image weight 1: no unconditional branch
    assert all(torch.equal(c["text"][2], null) for c in spy.calls)


def test_text_weight_zero_ignores_the_text_and_weights_one_give_the_full_branch():
    model = tiny_model().eval()
    frames = images(2)
    texts, others = ["open the drawer", "turn on the led"], ["push the block left", "close it"]
    a = model.sample(frames, texts, generators(3, 4), 4, 0.0, 1.5)
    b = model.sample(frames, others, generators(3, 4), 4, 0.0, 1.5)
    assert (a.int() - b.int()).abs().max() <= 1  # the same up to a rounding of the batch
    x, t = torch.randn(2, 12, 16, 16), torch.tensor(500)
    condition = model._encode(frames.float() / 127.5 - 1, sample=False)
    text, mask = model.encode_text(texts)
    other, other_mask = model.encode_text(others)

    def guided(text, mask, s_text, s_image):
        with torch.no_grad():
            return model.guided_noise(x, t, condition, text, mask, s_text, s_image)

    torch.testing.assert_close(guided(text, mask, 0.0, 1.5), guided(other, other_mask, 0.0, 1.5))
    assert float((guided(text, mask, 7.5, 1.5) - guided(other, other_mask, 7.5, 1.5)).abs().max()) > 1e-3
    with torch.no_grad():
        full = model.predict_noise(x, t, condition, text, mask)
    torch.testing.assert_close(guided(text, mask, 1.0, 1.0), full)  # weights 1: the fully conditioned branch
    torch.testing.assert_close(guided(text, mask, 1.0 + 1e-7, 1.0 - 1e-7), full, rtol=1e-4, atol=1e-4)  # 3 branches
    with torch.no_grad():  # the batched branches combine as guide() says
        null, null_mask = (v[None].expand(2, *v.shape) for v in model.null_text())
        branches = [model.predict_noise(x, t, c, txt, m) for c, txt, m in
                    ((condition, text, mask), (condition, null, null_mask), (torch.zeros_like(condition), null, null_mask))]
    torch.testing.assert_close(guided(text, mask, 7.5, 1.5), guide(*branches, 7.5, 1.5), rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(guided(text, mask, 3.0, 1.0), guide(*branches, 3.0, 1.0), rtol=1e-4, atol=1e-4)


def test_each_sample_draws_its_noise_from_its_own_generator():
    model = tiny_model().eval()
    instructions = ["open the drawer", "turn on the led", "push the block left"]
    together = model.sample(images(3), instructions, generators(7, 8, 9), 3, 2.0, 1.5)
    alone = model.sample(images(3)[1:2], instructions[1:2], generators(8), 3, 2.0, 1.5)
    assert (together[1:2].int() - alone.int()).abs().max() <= 1  # a batched conv may round differently
    again = model.sample(images(3), instructions, generators(7, 8, 9), 3, 2.0, 1.5)
    assert torch.equal(together, again)


# -- training -------------------------------------------------------------------------------------
def test_conditioning_dropout_draws_one_category_per_sample(monkeypatch):
    """p = 1/3 puts every sample in one of InstructPix2Pix's three cases: u < p text dropped,
    p <= u < 2p both, 2p <= u < 3p image only."""
    model = tiny_model(conditioning_dropout=1 / 3, augment=False)
    spy = UNetSpy(model, monkeypatch)
    n = 240
    batch = {"rgb_static": images(n, 1).clamp(min=1), "goal_rgb_static": images(n, 2),
             "instruction": ["open the drawer"] * n}
    model.compute_loss(batch, torch.Generator().manual_seed(0))
    _, condition = spy.calls[0]["sample"].chunk(2, dim=1)
    null, _ = model.null_text()
    text_dropped = np.array([torch.equal(t, null) for t in spy.calls[0]["text"]])
    image_dropped = (condition.flatten(1).abs().sum(1) == 0).numpy()
    u = torch.rand(n, generator=torch.Generator().manual_seed(0)).numpy()  # the loss's first draw
    np.testing.assert_array_equal(text_dropped, u < 2 / 3)
    np.testing.assert_array_equal(image_dropped, u >= 1 / 3)
    counts = [int((text_dropped & ~image_dropped).sum()), int((text_dropped & image_dropped).sum()),
              int((~text_dropped & image_dropped).sum())]
    assert sum(counts) == n and min(counts) > 50


@pytest.mark.parametrize("prediction_type, ratio", [("sample", 0.7), ("epsilon", 0.7), ("v_prediction", 0.85)])
def test_a_few_steps_on_a_tiny_set_lower_the_loss(prediction_type, ratio):
    model = tiny_model(augment=False, prediction_type=prediction_type)
    now = images(4, 1)  # the future is the present moved a pixel: learnable from the condition
    batch = {"rgb_static": now, "goal_rgb_static": now.roll(1, dims=3),
             "instruction": ["open the drawer", "turn on the led", "open the drawer", "push it"]}

    def mean_loss() -> float:
        with torch.no_grad():
            return float(np.mean([float(model.compute_loss(batch, torch.Generator().manual_seed(k))[0]) for k in range(8)]))

    before = mean_loss()
    optimizer = torch.optim.AdamW(model.unet.parameters(), lr=2e-3)
    for step in range(40):
        loss, _ = model.compute_loss(batch, torch.Generator().manual_seed(100 + step))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert mean_loss() < ratio * before


def test_wrong_image_size_is_a_clear_error():
    model = tiny_model()
    batch = {"rgb_static": torch.zeros(2, 3, 48, 48, dtype=torch.uint8), "goal_rgb_static": images(2),
             "instruction": ["a", "b"]}
    with pytest.raises(ValueError, match="image_size=32"):
        model.compute_loss(batch)


def test_configs_are_checked():
    with pytest.raises(ValueError, match="pretrained VAE"):
        SubgoalConfig(space="latent")
    with pytest.raises(ValueError, match="divisible"):
        SubgoalConfig(image_size=100)
    with pytest.raises(ValueError, match="conditioning_dropout"):
        SubgoalConfig(conditioning_dropout=0.5)
    with pytest.raises(ValueError, match="prediction_type"):
        SubgoalConfig(prediction_type="noise")
    assert named_config("cpu").output_size == 96 and named_config("ip2p").image_size == 256


# -- checkpoints ----------------------------------------------------------------------------------
def test_save_load_round_trip_gives_identical_samples(tmp_path):
    model = tiny_model().eval()
    path = model.save_pretrained(tmp_path / "m", {"step": 3})
    assert sorted(p.name for p in path.iterdir()) == ["config.json", "meta.json", "scheduler", "unet"]
    loaded = SubgoalModel.from_pretrained(path)
    instructions = ["open the drawer", "turn on the led"]
    expected = model.sample(images(2), instructions, generators(5, 6))
    assert torch.equal(loaded.sample(images(2), instructions, generators(5, 6)), expected)
    assert loaded.meta == {"step": 3} and loaded.config == model.config
    assert cli(["export", str(path), str(tmp_path / "half")]) == 0  # what ships: fp16 weights
    half = SubgoalModel.from_pretrained(tmp_path / "half")
    assert half.meta["exported_dtype"] == "float16"
    assert (half.sample(images(2), instructions, generators(5, 6)).int() - expected.int()).abs().float().mean() < 2


def test_missing_and_foreign_model_directories_are_named(tmp_path):
    with pytest.raises(CheckpointError, match="no such model directory"):
        SubgoalModel.from_pretrained(tmp_path / "nowhere")
    from susie_bench.models.diffusion_policy import DiffusionPolicy, named_config as policy_config

    policy = DiffusionPolicy(policy_config("tiny", "goal")).save_pretrained(tmp_path / "policy", {})
    with pytest.raises(CheckpointError, match="holds a 'diffusion_policy' model"):
        SubgoalModel.from_pretrained(policy)
    path = tiny_model().save_pretrained(tmp_path / "m", {})
    (path / "unet" / "config.json").unlink()
    with pytest.raises(CheckpointError, match="unet"):
        SubgoalModel.from_pretrained(path)


# -- InstructPix2Pix init -------------------------------------------------------------------------
IP2P_TINY = SubgoalConfig(image_size=SIZE, space="latent", text_encoder="clip", pretrained=True,
                          conditioning_dropout=0.0, num_inference_steps=3, output_size=SIZE)


def write_tiny_ip2p(root: Path, in_channels: int = 4) -> Path:
    """A randomly initialised InstructPix2Pix pipeline with tiny parts, saved the way
    ``StableDiffusionInstructPix2PixPipeline.save_pretrained`` saves it."""
    from diffusers import AutoencoderKL, EulerAncestralDiscreteScheduler, StableDiffusionInstructPix2PixPipeline
    from diffusers import UNet2DConditionModel
    from transformers import CLIPTextConfig, CLIPTextModel, CLIPTokenizer

    root.mkdir(parents=True, exist_ok=True)
    words = ["open", "the", "drawer", "turn", "on", "led", "push", "block", "left"]
    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for c in sorted(set("".join(words))):
        vocab.setdefault(c, len(vocab))
        vocab.setdefault(c + "</w>", len(vocab))
    (root / "vocab.json").write_text(json.dumps(vocab))
    (root / "merges.txt").write_text("#version: 0.2\n")  # no merges: words become letters
    tokenizer = CLIPTokenizer(str(root / "vocab.json"), str(root / "merges.txt"), model_max_length=16)
    torch.manual_seed(0)
    text = CLIPTextModel(CLIPTextConfig(vocab_size=len(vocab) + 2, hidden_size=32, intermediate_size=37,
                                        num_hidden_layers=2, num_attention_heads=4, max_position_embeddings=16,
                                        bos_token_id=0, eos_token_id=1, pad_token_id=1))
    unet = UNet2DConditionModel(sample_size=8, in_channels=in_channels, out_channels=4, block_out_channels=(16, 32),
                                layers_per_block=1, down_block_types=("DownBlock2D", "CrossAttnDownBlock2D"),
                                up_block_types=("CrossAttnUpBlock2D", "UpBlock2D"), cross_attention_dim=32,
                                norm_num_groups=8, attention_head_dim=(1, 2))
    vae = AutoencoderKL(block_out_channels=(8, 8, 8), down_block_types=("DownEncoderBlock2D",) * 3,
                        up_block_types=("UpDecoderBlock2D",) * 3, latent_channels=4, norm_num_groups=8,
                        layers_per_block=1)
    scheduler = EulerAncestralDiscreteScheduler(beta_schedule="scaled_linear", beta_start=0.00085, beta_end=0.012)
    pipeline = StableDiffusionInstructPix2PixPipeline(vae=vae, text_encoder=text, tokenizer=tokenizer, unet=unet,
                                                      scheduler=scheduler, safety_checker=None, feature_extractor=None,
                                                      requires_safety_checker=False)
    pipeline.save_pretrained(root / "pipeline")
    return root / "pipeline"


@pytest.fixture(scope="module")
def ip2p_init(tmp_path_factory) -> Path:
    return write_tiny_ip2p(tmp_path_factory.mktemp("ip2p"))


def test_ip2p_init_widens_a_text_to_image_unet_and_round_trips(ip2p_init, tmp_path):
    from diffusers import UNet2DConditionModel

    original = UNet2DConditionModel.from_pretrained(ip2p_init / "unet")
    model = SubgoalModel.from_config(IP2P_TINY, init=ip2p_init)
    conv = model.unet.conv_in
    assert conv.in_channels == 8 and model.unet.config.in_channels == 8
    torch.testing.assert_close(conv.weight[:, :4], original.conv_in.weight)
    assert float(conv.weight[:, 4:].abs().max()) == 0  # the image channels start at zero
    batch = {"rgb_static": images(2, 1), "goal_rgb_static": images(2, 2), "instruction": ["open the drawer", "turn on led"]}
    loss, _ = model.compute_loss(batch, torch.Generator().manual_seed(0))
    assert torch.isfinite(loss)
    model.eval()
    expected = model.sample(images(2), batch["instruction"], generators(1, 2))
    path = model.save_pretrained(tmp_path / "ours", {})
    assert {"unet", "vae", "text_encoder", "tokenizer", "scheduler"} <= {p.name for p in path.iterdir()}
    loaded = SubgoalModel.from_pretrained(path)
    assert loaded.unet.config.in_channels == 8
    assert torch.equal(loaded.sample(images(2), batch["instruction"], generators(1, 2)), expected)
    widened_again = SubgoalModel.from_config(IP2P_TINY, init=path)  # an 8-channel init is taken as is
    torch.testing.assert_close(widened_again.unet.conv_in.weight, model.unet.conv_in.weight)


def test_a_bad_init_is_a_clear_error(ip2p_init, tmp_path):
    with pytest.raises(CheckpointError, match="no such directory"):
        SubgoalModel.from_config(IP2P_TINY, init=tmp_path / "nowhere")
    partial = tmp_path / "partial"
    for part in ("unet", "scheduler"):
        (partial / part).mkdir(parents=True)
    (partial / "unet" / "config.json").write_text((ip2p_init / "unet" / "config.json").read_text())
    with pytest.raises(CheckpointError, match=r"missing vae/, text_encoder/, tokenizer/, scheduler/scheduler_config"):
        SubgoalModel.from_config(IP2P_TINY, init=partial)
    with pytest.raises(CheckpointError, match="pass --init DIR"):
        SubgoalModel.from_config(IP2P_TINY)
    with pytest.raises(CheckpointError, match="takes no --init"):
        SubgoalModel.from_config(named_config("tiny"), init=ip2p_init)


# -- data and text --------------------------------------------------------------------------------
def test_pairs_are_frame_t_and_the_frame_k_steps_later_within_the_window(tmp_path):
    from susie_bench.data.torch_dataset import subgoal_pairs

    root = write_dataset(tmp_path / "data", frames=60)
    pairs = subgoal_pairs(root, cache=False)
    ds = pairs.ds
    assert len(pairs) == sum(a.end - a.start + 1 for a in ds.annotations)
    for index in (0, 5, 20, len(pairs) - 1):
        sample = pairs[(index, 0)]
        i, ann = int(sample["frame_id"]), ds.annotations[int(pairs.annotation[index])]
        j = min(i + 20, ann.end)
        assert sample["goal_offset"] == j - i and sample["instruction"] == ann.instruction
        np.testing.assert_array_equal(sample["goal_rgb_static"].permute(1, 2, 0).numpy(), ds.frame(j)["rgb_static"])
    wide = subgoal_pairs(root, k_range=(11, 14), cache=False)
    assert {int(wide[(0, s)]["goal_offset"]) for s in range(30)} == {11, 12, 13}


def test_token_embeddings_are_cached_per_sentence(monkeypatch):
    encoded = []

    def counting(sentences):
        encoded.append(list(sentences))
        return fake_tokens(sentences)

    monkeypatch.setattr(text_encoder, "_encode_tokens", counting)
    first = text_encoder.embed_tokens(["open the drawer", "", "open the drawer"])
    assert [t.shape for t in first] == [(5, 384), (2, 384), (5, 384)] and encoded == [["", "open the drawer"]]
    again = text_encoder.embed_tokens(["open the drawer", "turn on the led"])
    assert encoded[1:] == [["turn on the led"]]
    np.testing.assert_array_equal(again[0], first[0])
    with pytest.raises(TypeError):
        text_encoder.embed_tokens("open the drawer")


@pytest.mark.slow  # loads the bundled MiniLM (several seconds)
def test_minilm_token_embeddings_pool_to_the_sentence_embedding(tmp_path, monkeypatch):
    monkeypatch.undo()
    monkeypatch.setenv("SUSIE_BENCH_CACHE", str(tmp_path))
    tokens = text_encoder.embed_tokens(["open the drawer", ""])
    assert tokens[1].shape == (2, 384)
    pooled = tokens[0].mean(0) / np.linalg.norm(tokens[0].mean(0))
    assert float(pooled @ text_encoder.embed(["open the drawer"])[0]) > 0.999


# -- the trainer ----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return write_dataset(tmp_path_factory.mktemp("subgoal_data"), frames=40)


def train_args(data: Path, out: Path, **overrides) -> trainer.TrainArgs:
    settings = dict(data=str(data), out=str(out), config="tiny", steps=4, batch_size=4, num_workers=0,
                    checkpoint_minutes=0.0, log_every=1, val_batches=1, progress=False, command=["test"])
    return trainer.TrainArgs(**{**settings, **overrides})


def test_training_writes_checkpoints_metrics_and_pictures(data, tmp_path):
    final = trainer.main(train_args(data, tmp_path / "run"))
    run = tmp_path / "run"
    assert final == run / "checkpoints" / "0000004" / "model"
    meta = json.loads((final / "meta.json").read_text())
    assert meta["step"] == 4 and meta["command"] == "test" and len(meta["data_fingerprint"]) == 64
    assert meta["kind"] == "subgoal" and "git_revision" in meta["git"]
    assert meta["instructions"] and all(sentences for sentences in meta["instructions"].values())  # for grounding
    rows = (run / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("step,loss") and len(rows) == 5 and rows[-1].split(",")[4]  # validation loss
    assert (run / "loss.png").stat().st_size > 1000 and (run / "samples.png").stat().st_size > 1000
    assert sorted(p.name for p in (run / "checkpoints").iterdir() if p.is_dir()) == ["0000003", "0000004"]
    assert (run / "checkpoints" / "LATEST").read_text().strip() == "0000004"
    model = SubgoalModel.from_pretrained(final)
    assert model.config == named_config("tiny")


def test_a_killed_run_resumes_to_the_same_weights(data, tmp_path, train_killed_after_checkpoint):
    from safetensors.torch import load_file

    uninterrupted = trainer.main(train_args(data, tmp_path / "a"))
    train_killed_after_checkpoint(trainer, train_args(data, tmp_path / "b"), step=2)
    resumed = trainer.main(train_args(data, tmp_path / "b", resume=True))
    a = load_file(uninterrupted / "unet" / "diffusion_pytorch_model.safetensors")
    b = load_file(resumed / "unet" / "diffusion_pytorch_model.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert (tmp_path / "a" / "metrics.csv").read_text().count("\n") == (tmp_path / "b" / "metrics.csv").read_text().count("\n")


def test_resume_refuses_changed_settings_and_a_used_directory(data, tmp_path):
    trainer.main(train_args(data, tmp_path / "run", steps=1))
    with pytest.raises(trainer.TrainingError, match="not empty"):
        trainer.main(train_args(data, tmp_path / "run", steps=1))
    with pytest.raises(trainer.TrainingError, match="other settings.*k_min"):
        trainer.main(train_args(data, tmp_path / "run", steps=1, k_min=10, resume=True))


def test_train_subgoal_command(data, ip2p_init, tmp_path, capsys):
    assert cli(["train", "subgoal", "--data", str(data), "--config", "tiny", "--steps", "2", "--batch-size", "2",
                "--num-workers", "0", "--out", str(tmp_path / "run"), "--no-progress", "--no-samples"]) == 0
    assert "model:" in capsys.readouterr().out
    assert (tmp_path / "run" / "loss.png").is_file() and not (tmp_path / "run" / "samples.png").exists()
    assert cli(["train", "subgoal", "--data", str(data), "--config", "ip2p", "--init", str(tmp_path / "nowhere"),
                "--out", str(tmp_path / "r2"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--init" in err and "nowhere" in err and not (tmp_path / "r2").exists()
    assert cli(["train", "subgoal", "--data", str(data), "--config", "ip2p", "--init", str(data), "--out",
                str(tmp_path / "r3"), "--no-progress"]) == 2
    assert "missing unet/, vae/, text_encoder/, tokenizer/, scheduler/" in capsys.readouterr().err


@pytest.mark.slow  # a 256 px latent model on the CPU: about a minute
def test_ip2p_config_trains_from_the_tiny_pipeline(data, ip2p_init, tmp_path):
    final = trainer.main(train_args(data, tmp_path / "run", config="ip2p", init=str(ip2p_init), steps=2, batch_size=2))
    model = SubgoalModel.from_pretrained(final)
    assert model.config.image_size == 256 and model.unet.config.in_channels == 8
