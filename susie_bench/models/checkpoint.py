"""Model directories in the ``save_pretrained`` / ``from_pretrained`` style of diffusers:

    <dir>/config.json         {"kind": ..., "format_version": 1, "config": {...}}
    <dir>/model.safetensors   the weights (the EMA weights, for a trained policy)
    <dir>/meta.json           how they were made: step, data fingerprint, git revision, command

Directories are written to a temporary sibling and renamed into place, so a kill never leaves
half a model under the final name. Every read error is a :class:`CheckpointError` naming the file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from susie_bench.files import atomic_path

FORMAT_VERSION = 1
CONFIG_FILE, WEIGHTS_FILE, META_FILE = "config.json", "model.safetensors", "meta.json"


class CheckpointError(ValueError):
    """A model directory is missing, unreadable, or holds another kind of model."""


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def save_model_dir(path: str | os.PathLike, kind: str, config: dict[str, Any], state_dict: dict[str, torch.Tensor],
                   meta: dict[str, Any], dtype: torch.dtype | None = None) -> Path:
    """Write a model directory atomically; ``dtype`` (e.g. float16) casts floating weights."""
    tensors = {k: (v.to(dtype) if dtype is not None and v.is_floating_point() else v).detach().cpu().contiguous()
               for k, v in state_dict.items()}
    with atomic_path(path) as tmp:
        tmp.mkdir()
        save_file(tensors, tmp / WEIGHTS_FILE)
        write_json(tmp / CONFIG_FILE, {"kind": kind, "format_version": FORMAT_VERSION, "config": config})
        write_json(tmp / META_FILE, meta)
    return Path(path)


def read_model_config(path: str | os.PathLike, kind: str) -> dict[str, Any]:
    """The ``config`` of the model directory ``path``, which must hold a model of ``kind``."""
    path = Path(path)
    if not path.is_dir():
        raise CheckpointError(f"{path}: no such model directory")
    header = read_json_object(path / CONFIG_FILE)
    if header.get("kind") != kind:
        raise CheckpointError(f"{path / CONFIG_FILE}: holds a {header.get('kind')!r} model, expected {kind!r}")
    if header.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path / CONFIG_FILE}: format version {header.get('format_version')}, "
                              f"this susie_bench reads {FORMAT_VERSION}")
    if not isinstance(header.get("config"), dict):
        raise CheckpointError(f"{path / CONFIG_FILE}: no config object")
    return header["config"]


def read_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The model directory's meta.json ({} if it has none)."""
    meta = Path(path) / META_FILE
    return read_json_object(meta) if meta.exists() else {}


def load_model_dir(path: str | os.PathLike, kind: str) -> tuple[dict[str, Any], dict[str, torch.Tensor], dict[str, Any]]:
    """(config, float32 state dict, meta) of a model directory holding a model of ``kind``."""
    path = Path(path)
    config = read_model_config(path, kind)
    weights = path / WEIGHTS_FILE
    if not weights.is_file():
        raise CheckpointError(f"{weights}: file not found")
    try:
        state = load_file(weights)
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(f"{weights}: unreadable ({e})") from None
    state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
    return config, state, read_meta(path)


def load_module(path: str | os.PathLike, kind: str, config_cls: Any, build: Any, device: torch.device | str,
                what: str) -> torch.nn.Module:
    """``build(config)`` (a torch module) with the weights of the model directory ``path``, in
    eval mode on ``device``; its ``meta`` attribute holds meta.json. ``what`` names the model
    in errors."""
    path = Path(path)
    config_dict, state, meta = load_model_dir(path, kind)
    try:
        config = config_cls.from_dict(config_dict)
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{path / CONFIG_FILE}: bad {what} config ({e})") from None
    model = build(config)
    try:
        model.load_state_dict(state)
    except RuntimeError as e:
        raise CheckpointError(f"{path / WEIGHTS_FILE}: does not match its config.json "
                              f"({str(e).splitlines()[0]})") from None
    model.meta = meta
    return model.to(device).eval()


def read_json_object(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{path}: file not found") from None
    except (OSError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{path}: unreadable ({e})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{path}: expected a JSON object")
    return data
