"""SuSIE: an image-editing diffusion model proposes a subgoal image, a goal-conditioned policy
reaches for it.

At every new instruction, and every ``subgoal_every`` (CALVIN: 20) steps after, the subgoal
model turns the current static camera frame and the instruction into a picture of the scene a
little further along (:class:`~susie_bench.models.subgoal.SubgoalModel`); in between, the
goal-conditioned diffusion policy (SuSIE's low level, the ``gcbc`` policy) acts toward the
current subgoal, whether or not it was reached (as in the paper).

Batched: ``act_batch`` runs the low-level policy for every chain in one forward pass of a
fixed row count, and makes each due subgoal in its own sampler call; each chain's noise comes
from its own ``torch.Generator`` (seeded by ``seed``), so a chain's subgoals and actions do not
depend, to the last bit, on which or how many chains share its batch.

The agent shows its subgoals through :meth:`SusieAgent.new_subgoal` (the optional agent hook
that ``susie-bench run --subgoals K`` draws pictures from; see :mod:`susie_bench.agents.base`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from susie_bench.agents.base import Observation
from susie_bench.agents.grounding import InstructionGrounding
from susie_bench.agents.policy_agent import DiffusionPolicyAgent, resolve_checkpoints
from susie_bench.data.images import resize_rgb
from susie_bench.models.preprocess import frames_to_batch
from susie_bench.models.subgoal import SubgoalModel

SUBGOAL_EVERY = 20  # CALVIN's k_test


class SusieAgent(DiffusionPolicyAgent):
    """``--agent susie``. Options (``--agent-kwarg``):

    - ``subgoal``: the subgoal model directory (default: the shipped ``subgoal-cpu``);
    - ``policy``: the goal-conditioned policy directory (default: the shipped ``gcbc-cpu``);
    - ``steps``, ``text_guidance``, ``image_guidance``: DDIM steps and guidance weights
      (default: the subgoal model's config; the cpu config's were chosen with
      ``benchmarks/subgoal_prediction.py``);
    - ``subgoal_every``: steps between subgoals (default 20, SuSIE's CALVIN setting);
    - ``grounding``: the instruction the subgoal model is given, ``"raw"`` (as it comes, the
      paper's; default), ``"nearest-task"`` or ``"discriminant"`` (a training sentence of the
      task found by the centroid's cosine or by a linear discriminant,
      :mod:`susie_bench.agents.grounding`);
    - ``device``, ``deterministic`` (the policy's sampling, default true), ``threads``,
      ``ensemble`` (temporal ensembling of the policy's chunks, default true).
    """

    conditioning = "goal"
    default_checkpoint = "gcbc-cpu"
    default_subgoal = "subgoal-cpu"

    @classmethod
    def model_dirs(cls, subgoal: str | os.PathLike | None = None, policy: str | os.PathLike | None = None,
                   **_other: Any) -> dict[str, Path]:
        return resolve_checkpoints("susie needs a subgoal model and a goal-conditioned policy.",
                                   subgoal=(subgoal, cls.default_subgoal), policy=(policy, cls.default_checkpoint))

    def __init__(self, subgoal: str | os.PathLike | None = None, policy: str | os.PathLike | None = None,
                 device: str = "cpu", steps: int | None = None, text_guidance: float | None = None,
                 image_guidance: float | None = None, subgoal_every: int = SUBGOAL_EVERY, deterministic: bool = True,
                 threads: int | None = None, ensemble: bool = True, grounding: str = "raw"):
        paths = self.model_dirs(subgoal=subgoal, policy=policy)
        if int(subgoal_every) < 1:
            raise ValueError(f"subgoal_every must be >= 1, got {subgoal_every}")
        super().__init__(checkpoint=paths["policy"], device=device, deterministic=deterministic, threads=threads,
                         ensemble=ensemble)
        self.checkpoints = {option: str(path) for option, path in paths.items()}
        self.subgoal_model = SubgoalModel.from_pretrained(paths["subgoal"], self.device)
        self.grounding = InstructionGrounding(grounding, self.subgoal_model.meta, str(paths["subgoal"]))
        config = self.subgoal_model.config
        self.steps = int(steps) if steps is not None else config.num_inference_steps
        self.text_guidance = float(text_guidance) if text_guidance is not None else config.text_guidance
        self.image_guidance = float(image_guidance) if image_guidance is not None else config.image_guidance
        self.subgoal_every = int(subgoal_every)
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")

    # -- per-chain state ------------------------------------------------------------------------
    def _slot(self, slot: int) -> dict:
        state = super()._slot(slot)
        if "subgoal_generator" not in state:
            state.update(subgoal_generator=torch.Generator().manual_seed(1_000_003 + slot), subgoal=None,
                         since_subgoal=0, new_subgoal=None)
        return state

    def seed(self, seed: int, slot: int = 0) -> None:
        super().seed(seed, slot)
        derived = int(np.random.SeedSequence([int(seed), 1]).generate_state(1, np.uint64)[0] >> 1)
        self._slot(slot)["subgoal_generator"].manual_seed(derived)

    def reset(self, instruction: str, slot: int = 0) -> None:
        super().reset(instruction, slot)
        state = self._slot(slot)
        state.update(subgoal=None, since_subgoal=0, new_subgoal=None, subgoal_instruction=self.grounding.sentence(instruction))

    def new_subgoal(self, slot: int = 0) -> np.ndarray | None:
        """The subgoal (uint8 (S, S, 3), the model's ``output_size``) made for ``slot`` during
        the latest ``act`` / ``act_batch`` call, or None if that call made none."""
        return self._slot(slot)["new_subgoal"]

    # -- acting ---------------------------------------------------------------------------------
    def _make_subgoals(self, observations: Sequence[Observation], slots: Sequence[int]) -> None:
        """New subgoals for the slots at a new instruction or whose subgoal is ``subgoal_every``
        steps old: one sampler call per subgoal, so that its rounding does not depend on how
        many other chains are due at the same step (which depends on the worker count); a
        batch of 8 was only 1.5x cheaper per subgoal on a CPU."""
        states = [self._slot(s) for s in slots]
        for state in states:
            state["new_subgoal"] = None
        due = [k for k, state in enumerate(states) if state["subgoal"] is None or state["since_subgoal"] >= self.subgoal_every]
        if not due:
            return
        model = self.subgoal_model
        policy_size = self.policy.config.image_size
        for k in due:
            current = frames_to_batch([observations[k]["rgb_static"]], model.config.image_size).to(self.device)
            generated = model.sample(current, [states[k]["subgoal_instruction"]], [states[k]["subgoal_generator"]],
                                     self.steps, self.text_guidance, self.image_guidance)
            image = generated[0].permute(1, 2, 0).cpu().numpy()
            states[k].update(subgoal=frames_to_batch([image], policy_size)[0], since_subgoal=0,
                             new_subgoal=resize_rgb(image, model.config.output_size))

    def _condition(self, observations: Sequence[Observation], slots: Sequence[int]) -> dict[str, torch.Tensor]:
        return {"goal_rgb_static": torch.stack([self._slot(s)["subgoal"] for s in slots])}

    def act_batch(self, observations: Sequence[Observation], slots: Sequence[int]) -> np.ndarray:
        self._make_subgoals(observations, slots)
        actions = super().act_batch(observations, slots)
        for s in slots:
            self._slot(s)["since_subgoal"] += 1
        return actions
