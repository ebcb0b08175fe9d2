"""MOO's training samples: language-labelled samples with the object-of-interest mask channel
and the instruction's entities masked out (Stone et al.; the SuSIE paper's MOO baseline).

Each sample of a :class:`~susie_bench.data.torch_dataset.CalvinTrainingDataset` (built with
``labelled_only=True``) gets

- ``mask``: float32 (1, S, S), :func:`~susie_bench.envs.boxes.mask_image` of the
  entities' boxes in the first frame of its language window (a MOO agent detects once, when the
  instruction arrives), with an open-vocabulary detector's errors drawn per sample: a miss, a
  box from another window's object instead ("wrong object"), and jitter of centre and size;
- ``lang_emb``: the embedding of the masked instruction ("push the object of interest to the
  left"), and ``instruction`` that text; with probability ``language_dropout`` both are blanked
  (zeros, ""). Why: trained on the masked instruction alone, a policy learns to read the task
  from the training phrasings and ignores the mask (zeroing the mask barely changed its actions),
  then fails on CALVIN's held-out evaluation phrasings. Samples without language can only be
  solved from the mask, so the policy must learn to use it. Measured offline (R^2 of the
  deterministic first actions on 128 labelled training frames): without dropout, after 20k
  steps, zeroing the mask moved x only from 0.64 to 0.62; with 0.3, after 9.8k steps, zeroing
  it took x from 0.47 to 0.31, and shuffling the masks across frames to 0.16 (yaw 0.67 to 0.42).

Boxes come from the split's entity-boxes cache (:mod:`susie_bench.data.boxes`; for bridge-like
data, every trajectory's first frame, :mod:`susie_bench.data.widowx_boxes`). The error draw
of an index ``(index, seed)`` depends on that seed only, like the goal offset.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import numpy as np
import torch
from torch.utils.data import Dataset

from susie_bench.data.boxes import EntityBoxes
from susie_bench.data.torch_dataset import CalvinTrainingDataset
from susie_bench.data.widowx_boxes import TrajectoryBoxes
from susie_bench.envs.boxes import BoxNoise, jittered_box, mask_image


LANGUAGE_DROPOUT = 0.3


class MooTrainingDataset(Dataset):
    def __init__(self, base: CalvinTrainingDataset, boxes: EntityBoxes | TrajectoryBoxes, mask_size: int,
                 embed_fn: Callable[[Sequence[str]], np.ndarray], noise: BoxNoise = BoxNoise(),
                 language_dropout: float = LANGUAGE_DROPOUT):
        if not base.labelled_only:
            raise ValueError("MOO trains on language-labelled windows: build the base dataset with labelled_only=True")
        if not 0.0 <= language_dropout < 1.0:
            raise ValueError(f"language_dropout must be in [0, 1), got {language_dropout}")
        self.base, self.boxes, self.mask_size, self.noise = base, boxes, mask_size, noise
        self.language_dropout = language_dropout
        annotations = base.ds.annotations
        self.masked = [boxes.entities(a).masked_instruction for a in range(len(annotations))]
        unique = sorted(set(self.masked))
        vectors = np.asarray(embed_fn(unique), dtype=np.float32)
        by_text = dict(zip(unique, vectors))
        self.masked_emb = np.stack([by_text[t] for t in self.masked]) if self.masked else np.zeros((0, 384), np.float32)
        # Each window's boxes in its first frame; "wrong objects" are drawn from these.
        self.window_boxes = [boxes.boxes(ann.start, a) for a, ann in enumerate(annotations)]
        self.object_pool = [b[0] for b in self.window_boxes if b[0] is not None]

    @property
    def ds(self):
        """The split being read (a CalvinDataset), as CalvinTrainingDataset.ds."""
        return self.base.ds

    def state_statistics(self) -> tuple[np.ndarray, np.ndarray]:
        return self.base.state_statistics()

    def action_statistics(self) -> tuple[np.ndarray, np.ndarray]:
        return self.base.action_statistics()

    def __len__(self) -> int:
        return len(self.base)

    def _perturbed(self, box, rng: np.random.Generator):
        u_miss, u_wrong, u_pick = rng.random(3)
        noise = rng.normal(size=4)
        if box is None or u_miss < self.noise.miss_rate:
            return None
        if u_wrong < self.noise.wrong_object_rate and self.object_pool:
            box = self.object_pool[min(int(u_pick * len(self.object_pool)), len(self.object_pool) - 1)]
        size = self.boxes.size
        return jittered_box(box, noise, self.noise.jitter, self.noise.size_jitter, size, size)

    def __getitem__(self, index: int | tuple[int, int]) -> dict[str, object]:
        index, seed = index if isinstance(index, tuple) else (index, None)
        sample = self.base[(index, seed) if seed is not None else index]
        a = int(self.base.annotation[index])
        rng = np.random.default_rng(None if seed is None else [seed, 1])
        boxes = tuple(self._perturbed(box, rng) for box in self.window_boxes[a])
        sample["mask"] = torch.from_numpy(mask_image(boxes, self.mask_size, self.boxes.size))[None]
        if rng.random() < self.language_dropout:  # drawn after the boxes: their draw is unchanged
            sample["lang_emb"], sample["instruction"] = torch.zeros(self.masked_emb.shape[1]), ""
        else:
            sample["lang_emb"], sample["instruction"] = torch.from_numpy(self.masked_emb[a].copy()), self.masked[a]
        return sample
