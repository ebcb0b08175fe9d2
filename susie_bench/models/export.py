"""Shipping a trained model: a copy of its directory with the weights cast to half precision."""

from __future__ import annotations

import os
from pathlib import Path

import torch

from susie_bench.models.checkpoint import CONFIG_FILE, load_model_dir, read_json_object, save_model_dir
from susie_bench.models.subgoal import SubgoalModel
from susie_bench.models.video import VideoModel


def export_model_dir(src: str | os.PathLike, dst: str | os.PathLike, dtype: torch.dtype = torch.float16) -> Path:
    """A copy of the model directory ``src`` at ``dst`` with its floating weights cast to
    ``dtype`` (what ships with susie_bench: fp16 halves the size, and the models load it back
    as float32); meta.json gains where it came from."""
    src = Path(src)
    header = read_json_object(src / CONFIG_FILE)
    if header.get("kind") in ("subgoal_model", "video_model"):  # diffusers' component directories
        model = {"subgoal_model": SubgoalModel, "video_model": VideoModel}[header["kind"]].from_pretrained(src)
        meta = {**model.meta, "exported_from": str(src.resolve()), "exported_dtype": str(dtype).removeprefix("torch.")}
        return model.save_pretrained(dst, meta, dtype)
    config, state, meta = load_model_dir(src, header.get("kind"))
    meta = {**meta, "exported_from": str(src.resolve()), "exported_dtype": str(dtype).removeprefix("torch.")}
    return save_model_dir(dst, header["kind"], config, state, meta, dtype)
