"""MOO: LCBC with a 4th image channel marking the object of interest (1.0) and the target place
(0.5), the two replaced in the instruction by "the object of interest" / "the target place".

When an instruction arrives the agent extracts its entities from the text, asks its detector
for their boxes in the current static camera image, and keeps that mask for the whole
instruction. The default detector is ground truth (segmentation of the simulator, as the
SuSIE paper gave MOO ground-truth masks at test time): reading the simulator for that is this
agent's only privileged step. In a CALVIN scene the entities are CALVIN's
(:mod:`susie_bench.tasks.calvin.entities`), in a WidowX scene the scene's objects
(:mod:`susie_bench.tasks.widowx.entities`); a policy trained on bridge-like data acts in the
WidowX scenes (the harness checks the action convention).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from susie_bench.agents.base import Observation
from susie_bench.agents.detection import GroundTruthDetector, PerturbedDetector, WidowXGroundTruthDetector, mask_image
from susie_bench.agents.policy_agent import DiffusionPolicyAgent
from susie_bench.envs.calvin.segmentation import STATIC_IMAGE_SIZE
from susie_bench.envs.widowx.env import WidowXEnv
from susie_bench.tasks.calvin.entities import extract_entities as calvin_entities
from susie_bench.tasks.widowx.entities import extract_entities as widowx_entities
from susie_bench.text_encoder import embed


class MOOAgent(DiffusionPolicyAgent):
    """``--agent moo``: options as LCBC's (default checkpoint ``moo-cpu``), plus ``detector``:
    ``"ground-truth"`` (default) or ``"perturbed"`` (ground truth with an open-vocabulary
    detector's errors, seeded per chain)."""

    conditioning = "language_mask"
    default_checkpoint = "moo-cpu"

    def __init__(self, *args: Any, detector: str = "ground-truth", **kwargs: Any):
        super().__init__(*args, **kwargs)
        if detector not in ("ground-truth", "perturbed"):
            raise ValueError(f"detector must be 'ground-truth' or 'perturbed', got {detector!r}")
        self.detector_name = detector
        self._calvin_detector = GroundTruthDetector(size=STATIC_IMAGE_SIZE)
        self._widowx_detector = WidowXGroundTruthDetector()

    def attach(self, env: Any, slot: int = 0) -> None:
        self._slot(slot)["env"] = env

    def seed(self, seed: int, slot: int = 0) -> None:
        super().seed(seed, slot)
        self._slot(slot)["detector_rng"] = np.random.default_rng([int(seed), 2])

    def reset(self, instruction: str, slot: int = 0) -> None:
        super().reset(instruction, slot)
        state = self._slot(slot)
        if state.get("env") is None:
            raise RuntimeError("moo needs the env (attach) for its ground-truth detector")
        env = getattr(state["env"], "unwrapped", state["env"])
        if isinstance(env, WidowXEnv):
            entities = widowx_entities(instruction, env.scene.objects)
            detector, source_size = self._widowx_detector, self._widowx_detector.locator(env).size[0]
        else:
            entities, detector, source_size = calvin_entities(instruction), self._calvin_detector, STATIC_IMAGE_SIZE
        if self.detector_name == "perturbed":
            detector = PerturbedDetector(detector, state.setdefault("detector_rng", np.random.default_rng(slot)),
                                         size=source_size)
        boxes = detector.boxes(None, env, entities)
        state["mask"] = torch.from_numpy(mask_image(boxes, self.policy.config.image_size, source_size))[None]
        state["lang_emb"] = torch.from_numpy(np.asarray(embed([entities.masked_instruction])[0], dtype=np.float32))

    def _condition(self, observations: Sequence[Observation], slots: Sequence[int]) -> dict[str, torch.Tensor]:
        return {"lang_emb": torch.stack([self._slot(s)["lang_emb"] for s in slots]),
                "mask": torch.stack([self._slot(s)["mask"] for s in slots])}
