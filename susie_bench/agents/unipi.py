"""UniPi (Du et al. 2023): plan in pixels with a text-conditioned video model, act with an
inverse dynamics model.

At every new instruction, and whenever the last plan's actions are used up, the video model
turns the current static camera frame and the instruction into a clip of H frames s_t ..
s_t+H-1 (:class:`~susie_bench.models.video.VideoModel`); the inverse dynamics model
(:class:`~susie_bench.models.inverse_dynamics.InverseDynamicsModel`) infers the action between
every two consecutive generated frames, and the first ``horizon`` of those H - 1 actions run
open loop (its mean, the gripper binarised). Then a new clip is made from the last real frame.

Batched: ``act_batch`` steps every chain at once and makes each due plan in its own sampler
call and inverse-dynamics pass; each chain's starting noise comes from its own
``torch.Generator`` (seeded by ``seed``), so its plans do not depend, to the last bit, on which
or how many chains share its batch.

The agent shows its plans through :meth:`UniPiAgent.new_plan` (the optional agent hook that
``susie-bench run --plans K`` draws clips from; see :mod:`susie_bench.agents.base`).
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from susie_bench.agents.base import Observation
from susie_bench.agents.policy_agent import described_convention, env_actions, resolve_checkpoints
from susie_bench.models.inverse_dynamics import InverseDynamicsModel
from susie_bench.models.preprocess import frames_to_batch
from susie_bench.models.video import VideoModel


def clip_actions(dynamics_model: InverseDynamicsModel, clips: np.ndarray, horizon: int) -> np.ndarray:
    """The first ``horizon`` actions UniPi reads off each clip (n, H, S, S, 3), uint8: the inverse
    dynamics model's mean between consecutive frames, as the env takes them (gripper binarised,
    clipped to the bounds of the model's action convention); float32 (n, horizon, 7)."""
    size, device = dynamics_model.config.image_size, next(dynamics_model.parameters()).device
    now = frames_to_batch([frame for clip in clips for frame in clip[:horizon]], size)
    after = frames_to_batch([frame for clip in clips for frame in clip[1:horizon + 1]], size)
    actions = dynamics_model.predict(now.to(device), after.to(device)).cpu().numpy()
    return env_actions(actions, dynamics_model.config.action_convention).reshape(len(clips), horizon, -1)


class UniPiAgent:
    """``--agent unipi``. Options (``--agent-kwarg``):

    - ``video``: the video model directory (default: the shipped ``video-cpu``);
    - ``inverse_dynamics``: the inverse dynamics model directory (default: the shipped
      ``inverse-dynamics-cpu``);
    - ``horizon``: actions run open loop from each plan, 1 .. H - 1 (default H - 1, UniPi's;
      H, the clip length, is the video model's ``frames``);
    - ``steps``, ``text_guidance``: DDIM steps and text guidance (default: the video model's config);
    - ``device``, ``threads``.
    """

    obs_mode = "rgb"
    batch_size = 8
    default_video = "video-cpu"
    default_inverse_dynamics = "inverse-dynamics-cpu"

    @classmethod
    def describe(cls, **kwargs: Any) -> dict[str, Any]:
        """The actions the agent gives (its inverse dynamics model's convention), for the
        harness's check of the env."""
        return described_convention(cls.model_dirs(**kwargs)["inverse_dynamics"], InverseDynamicsModel.kind)

    @classmethod
    def model_dirs(cls, video: str | os.PathLike | None = None, inverse_dynamics: str | os.PathLike | None = None,
                   **_other: Any) -> dict[str, Path]:
        """The model directories the agent made with these keyword arguments loads, by option."""
        return resolve_checkpoints("unipi needs a video model and an inverse dynamics model.",
                                   video=(video, cls.default_video),
                                   inverse_dynamics=(inverse_dynamics, cls.default_inverse_dynamics))

    def __init__(self, video: str | os.PathLike | None = None, inverse_dynamics: str | os.PathLike | None = None,
                 device: str = "cpu", horizon: int | None = None, steps: int | None = None,
                 text_guidance: float | None = None, threads: int | None = None):
        paths = self.model_dirs(video=video, inverse_dynamics=inverse_dynamics)
        if threads is not None:
            torch.set_num_threads(int(threads))
        self.device = torch.device(device)
        self.checkpoints = {option: str(path) for option, path in paths.items()}
        self.video_model = VideoModel.from_pretrained(paths["video"], self.device)
        self.dynamics_model = InverseDynamicsModel.from_pretrained(paths["inverse_dynamics"], self.device)
        self.action_convention = self.dynamics_model.config.action_convention
        config = self.video_model.config
        self.horizon = int(horizon) if horizon is not None else config.frames - 1
        if not 1 <= self.horizon <= config.frames - 1:
            raise ValueError(f"horizon must be in 1 .. {config.frames - 1} (the video model makes {config.frames} "
                             f"frames, so {config.frames - 1} actions), got {horizon}")
        self.steps = int(steps) if steps is not None else config.num_inference_steps
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        self.text_guidance = float(text_guidance) if text_guidance is not None else config.text_guidance
        self._slots: dict[int, dict[str, Any]] = {}

    # -- per-chain state ------------------------------------------------------------------------
    def _slot(self, slot: int) -> dict[str, Any]:
        if slot not in self._slots:
            self._slots[slot] = {"generator": torch.Generator().manual_seed(1_000_003 + slot), "instruction": None,
                                 "lang_emb": None, "plan": deque(), "new_plan": None}
        return self._slots[slot]

    def seed(self, seed: int, slot: int = 0) -> None:
        self._slot(slot)["generator"].manual_seed(int(seed))

    def reset(self, instruction: str, slot: int = 0) -> None:
        from susie_bench.text_encoder import embed  # MiniLM, loaded on first use

        state = self._slot(slot)
        state.update(instruction=instruction, lang_emb=torch.from_numpy(embed([instruction])[0].copy()),
                     new_plan=None)
        state["plan"].clear()

    def new_plan(self, slot: int = 0) -> np.ndarray | None:
        """The clip (uint8 (H, S, S, 3), frame 0 the model's copy of the current frame) made for
        ``slot`` during the latest ``act`` / ``act_batch`` call, or None if that call made none."""
        return self._slot(slot)["new_plan"]

    # -- acting ---------------------------------------------------------------------------------
    def _plan(self, observations: Sequence[Observation], slots: Sequence[int]) -> None:
        """New plans for the slots at a new instruction or whose plan is used up: one sampler
        call and one inverse-dynamics pass per plan, so that its rounding does not depend on how
        many other chains are due at the same step (which depends on the worker count); a batch
        of 8 was only 10% cheaper per plan on a CPU."""
        states = [self._slot(s) for s in slots]
        for state in states:
            state["new_plan"] = None
        due = [k for k, state in enumerate(states) if not state["plan"]]
        if not due:
            return
        model = self.video_model
        for k in due:
            current = frames_to_batch([observations[k]["rgb_static"]], model.config.image_size).to(self.device)
            clip = model.sample(current, states[k]["lang_emb"][None], [states[k]["generator"]], self.steps,
                                self.text_guidance)
            clip = clip.permute(0, 1, 3, 4, 2).cpu().numpy()  # (1, H, S, S, 3)
            states[k]["plan"].extend(clip_actions(self.dynamics_model, clip, self.horizon)[0])
            states[k]["new_plan"] = clip[0]

    def act_batch(self, observations: Sequence[Observation], slots: Sequence[int]) -> np.ndarray:
        self._plan(observations, slots)
        return np.stack([self._slot(s)["plan"].popleft() for s in slots])

    def act(self, obs: Observation) -> np.ndarray:
        return self.act_batch([obs], [0])[0]
