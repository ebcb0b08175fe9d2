"""What the paper's models train on, as a torch ``Dataset`` over a split in CALVIN's layout.

One sample is built around a frame ``i`` of a recording ``[start, end]``:

- ``rgb_static``, ``rgb_gripper`` (and any other ``image_keys``) at ``i``: uint8 (C, H, W);
- ``actions``: ``rel_actions`` of ``i .. i + action_chunk - 1``, float32 (chunk, 7), padded
  past the recording's end by repeating its last action (SuSIE's policy predicts chunks of 4);
- ``goal_rgb_static`` (``goal_keys``) at ``j = min(i + d, clip_end)`` with ``d`` uniform in
  ``goal_range = (low, high)``, high exclusive: (0, 25) is the policy's [0, 24], (20, 21) the
  subgoal model's k = 20. ``clip_end`` is the recording's end, or the language window's end
  when ``labelled_only`` (SuSIE's pairs come from labelled clips); ``goal_offset = j - i``;
- ``instruction`` (str, "" if none), ``lang_emb`` (384, float32, zeros if none),
  ``has_language``: from the language window ``i`` lies in (with ``labelled_only`` every
  (window, frame) pair is a sample, as in CALVIN's language datasets). With ``paraphrases``
  the sentence is drawn afresh for every sample among all the distinct sentences the split's
  windows give that window's task, so each window is seen with every phrasing of its task,
  not only the one it was labelled with;
- ``robot_obs`` float32 (15,) at ``i``, and ``goal_robot_obs`` at ``j`` when there are goal
  images (what the policy's state-prediction loss regresses), ``frame_id``.

Data without actions (video clips, :mod:`susie_bench.collection.bridge`): ``action_key=None``
and ``state_key=None`` leave ``actions`` and ``robot_obs`` out of the samples (``has_actions``
says which kind a sample is); the rest, the (frame, instruction, goal frame) triple a subgoal
model trains on, is the same. The WidowX data stores its actions under ``"actions"`` (BridgeData's
7-d convention): ``action_key="actions"`` (:func:`susie_bench.data.bridge_dataset.bridge_dataset`
chooses the keys from the split's manifest).

``image_size`` resizes every image to that side (with :func:`susie_bench.data.images.resize_rgb`,
as the collector and the agents do), for CALVIN's own 200 px files and a smaller model.

An index may be ``(index, seed)``: the goal offset (and the paraphrase) is then drawn from that
seed instead of torch's generator, which makes a batch a function of its indices and seeds
alone (the trainer's exact resume).

Frames come from a packed cache (:mod:`susie_bench.data.packed`, built on first use) unless
``cache=False``; per-frame npz reads are several times slower (``benchmarks/data_throughput.py``).
``pack_images=False`` packs the small arrays only (actions, states: the keys a sample reads for
several frames) and reads the images from the frame files, about 1 ms of a core per image, for a
collection whose images would not fit the disk a second time (a CALVIN-scale one at 96 px).
Random goal offsets and paraphrases come from torch's generator, which ``DataLoader`` seeds per
worker.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from susie_bench.data.calvin_dataset import CalvinDataset, DatasetError
from susie_bench.data.images import resize_rgb
from susie_bench.data.calvin_format import LANG_DIR, LANG_FILE
from susie_bench.data.packed import build_packed
from susie_bench.text_encoder import EMBEDDING_DIM

ACTION_KEY = "rel_actions"


class CalvinTrainingDataset(Dataset):
    def __init__(
        self,
        root: str | os.PathLike,
        split: str = "training",
        *,
        action_chunk: int = 4,
        goal_range: tuple[int, int] = (0, 25),
        labelled_only: bool = False,
        image_keys: Sequence[str] = ("rgb_static", "rgb_gripper"),
        goal_keys: Sequence[str] = ("rgb_static",),
        cache: bool = True,
        cache_dir: str | os.PathLike | None = None,
        image_size: int | None = None,
        action_key: str | None = ACTION_KEY,
        state_key: str | None = "robot_obs",
        paraphrases: bool = False,
        progress: bool = False,
        pack_images: bool = True,
    ):
        low, high = goal_range
        if not 0 <= low < high:
            raise ValueError(f"goal_range must be (low, high) with 0 <= low < high, got {goal_range}")
        if action_chunk < 1:
            raise ValueError(f"action_chunk must be >= 1, got {action_chunk}")
        self.ds = CalvinDataset(root, split)
        if labelled_only and not self.ds.annotations:
            raise DatasetError(f"{self.ds.dir / LANG_DIR / LANG_FILE}: no language annotations, and this dataset "
                               "needs language-labelled windows")
        self.image_size = image_size
        self.action_chunk, self.goal_range, self.labelled_only = action_chunk, (low, high), labelled_only
        self.image_keys, self.goal_keys = tuple(image_keys), tuple(goal_keys)
        self.action_key, self.state_key = action_key, state_key
        self.paraphrases = self._task_sentences() if paraphrases else None
        extra = [key for key in (action_key, state_key) if key is not None]
        images = {*self.image_keys, *self.goal_keys}
        keys = sorted({*extra, *images})
        # A first build reads every frame file (minutes for a 300k-frame split): `progress` shows it.
        self.packed = (build_packed(self.ds, keys, Path(cache_dir) if cache_dir else None, progress=progress,
                                    file_keys=() if pack_images else sorted(images)) if cache else None)
        self._index_samples()

    def _index_samples(self) -> None:
        """Per sample: frame id, recording end, goal clip end, annotation (-1: none)."""
        ds = self.ds
        episode_end = np.empty(len(ds), dtype=np.int64)
        pos = 0
        for start, end in ds.episodes:
            episode_end[pos:pos + end - start + 1] = end
            pos += end - start + 1
        row_of = {int(f): k for k, f in enumerate(ds.frame_ids)}
        if self.labelled_only:
            frames, ends, clip_ends, anns = [], [], [], []
            for a, ann in enumerate(ds.annotations):
                window = np.arange(ann.start, ann.end + 1)
                frames.append(window)
                ends.append(episode_end[[row_of[int(f)] for f in window]])
                clip_ends.append(np.full(len(window), ann.end))
                anns.append(np.full(len(window), a))
            cat = (lambda parts: np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64))
            self.frame, self.episode_end, self.clip_end, self.annotation = map(cat, (frames, ends, clip_ends, anns))
        else:
            self.frame, self.episode_end = ds.frame_ids.astype(np.int64), episode_end
            self.clip_end = episode_end
            self.annotation = np.full(len(ds), -1, dtype=np.int64)
            for a, ann in enumerate(ds.annotations):  # a frame in several windows keeps the first
                rows = [row_of[f] for f in range(ann.start, ann.end + 1)]
                free = [r for r in rows if self.annotation[r] < 0]
                self.annotation[free] = a

    def _task_sentences(self) -> dict[str, list[int]]:
        """Per task, one annotation index per distinct sentence (the first that has it)."""
        if not self.ds.annotations:
            raise DatasetError(f"{self.ds.dir / LANG_DIR / LANG_FILE}: no language annotations to draw "
                               "paraphrases from")
        first: dict[tuple[str, str], int] = {}
        for a, ann in enumerate(self.ds.annotations):
            first.setdefault((ann.task, ann.instruction), a)
        sentences: dict[str, list[int]] = {}
        for (task, _), a in first.items():
            sentences.setdefault(task, []).append(a)
        return sentences

    def __len__(self) -> int:
        return len(self.frame)

    def _read(self, frame_ids: np.ndarray, keys: Sequence[str]) -> dict[str, np.ndarray]:
        """``keys`` of ``frame_ids``, stacked: from the packed cache (which reads the keys it
        leaves in the frame files from there), or from the frame files (each opened once)."""
        if self.packed is not None:
            return self.packed.read(keys, frame_ids)
        return self.ds.frames(frame_ids, keys)

    def state_statistics(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of the robot state over the split's frames (every 10th)."""
        if self.state_key is None:
            raise DatasetError(f"{self.ds.dir}: this dataset reads no robot state (state_key=None)")
        states = self._read(self.ds.frame_ids[::10].astype(np.int64), (self.state_key,))[self.state_key]
        return states.mean(0).astype(np.float32), states.std(0).astype(np.float32)

    def action_statistics(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation of the actions over the split's frames (every 10th)."""
        if self.action_key is None:
            raise DatasetError(f"{self.ds.dir}: this dataset reads no actions (action_key=None)")
        actions = self._read(self.ds.frame_ids[::10].astype(np.int64), (self.action_key,))[self.action_key]
        return actions.mean(0).astype(np.float32), actions.std(0).astype(np.float32)

    def _image(self, image: np.ndarray) -> torch.Tensor:
        if self.image_size is not None:
            image = resize_rgb(image, self.image_size)
        return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)

    def __getitem__(self, index: int | tuple[int, int]) -> dict[str, object]:
        index, seed = index if isinstance(index, tuple) else (index, None)
        i, end, clip_end, a = (int(v[index]) for v in (self.frame, self.episode_end, self.clip_end, self.annotation))
        low, high = self.goal_range
        rng = np.random.default_rng(seed) if seed is not None else None
        offset = int(rng.integers(low, high)) if rng is not None else int(torch.randint(low, high, ()))
        j = min(i + offset, clip_end)
        chunk = np.minimum(np.arange(i, i + self.action_chunk), end)  # repeat the last action
        state = (self.state_key,) if self.state_key is not None else ()
        now = self._read(np.array([i]), (*self.image_keys, *state))
        goal = self._read(np.array([j]), (*self.goal_keys, *(state if self.goal_keys else ())))
        sample: dict[str, object] = {key: self._image(now[key][0]) for key in self.image_keys}
        for key in self.goal_keys:
            sample[f"goal_{key}"] = self._image(goal[key][0])
        if self.action_key is not None:
            actions = self._read(chunk, (self.action_key,))[self.action_key]
            sample["actions"] = torch.from_numpy(actions.astype(np.float32))
        if self.state_key is not None:
            sample["robot_obs"] = torch.from_numpy(now[self.state_key][0].astype(np.float32))
            if self.goal_keys:
                sample["goal_robot_obs"] = torch.from_numpy(goal[self.state_key][0].astype(np.float32))
        sample["has_actions"] = self.action_key is not None
        if a >= 0 and self.paraphrases is not None:
            choices = self.paraphrases[self.ds.annotations[a].task]
            pick = int(rng.integers(len(choices))) if rng is not None else int(torch.randint(len(choices), ()))
            a = choices[pick]
        ann = self.ds.annotations[a] if a >= 0 else None
        sample["instruction"] = ann.instruction if ann else ""
        sample["lang_emb"] = torch.from_numpy(ann.embedding.copy()) if ann else torch.zeros(EMBEDDING_DIM)
        sample["has_language"] = ann is not None
        sample["frame_id"] = i
        sample["goal_offset"] = j - i
        return sample


# CALVIN's k for SuSIE's subgoal model: the frame exactly 20 steps ahead (the spec's
# k_min 20, k_max 21; Bridge and human video: 11, 14).
SUBGOAL_K_RANGE = (20, 21)


def subgoal_pairs(root: str | os.PathLike, split: str = "training", k_range: tuple[int, int] = SUBGOAL_K_RANGE,
                  image_size: int | None = None, **kwargs) -> CalvinTrainingDataset:
    """The subgoal model's training pairs: ``(rgb_static at t, instruction) -> goal_rgb_static``
    at ``t + k``, ``k`` uniform in ``k_range`` (high exclusive) and clipped to the end of the
    language window that ``t`` lies in; every (window, frame) pair of the labelled windows is a
    sample. The samples are :class:`CalvinTrainingDataset`'s (they also carry the action chunk
    and ``robot_obs``, which the subgoal model ignores), read from the same packed cache as the
    policies'."""
    return CalvinTrainingDataset(root, split, labelled_only=True, goal_range=k_range, image_keys=("rgb_static",),
                                 goal_keys=("rgb_static",), image_size=image_size, **kwargs)


def transition_pairs(root: str | os.PathLike, split: str = "training", image_size: int | None = None,
                     **kwargs) -> CalvinTrainingDataset:
    """UniPi's inverse-dynamics samples over every frame (labelled or not): ``rgb_static`` at
    ``t``, ``goal_rgb_static`` at ``t + 1`` and ``actions`` (1, 7), the action taken at ``t``.
    At a recording's last frame the "next" frame is the frame itself (``goal_offset`` 0)."""
    return CalvinTrainingDataset(root, split, action_chunk=1, goal_range=(1, 2), labelled_only=False,
                                 image_keys=("rgb_static",), goal_keys=("rgb_static",), image_size=image_size, **kwargs)


class VideoClips(CalvinTrainingDataset):
    """UniPi's video-model samples: for every (language window, frame ``t``) pair,
    ``video`` uint8 (frames, 3, S, S), the static camera's frames ``t .. t + frames - 1``
    (frame 0 the current one), padded past the window's end by repeating its last frame, beside
    the instruction and its ``lang_emb`` (and :class:`CalvinTrainingDataset`'s other keys,
    which the video model ignores)."""

    def __init__(self, root: str | os.PathLike, split: str = "training", *, frames: int,
                 image_size: int | None = None, **kwargs):
        if frames < 1:
            raise ValueError(f"frames must be >= 1, got {frames}")
        super().__init__(root, split, labelled_only=True, action_chunk=1, goal_range=(0, 1),
                         image_keys=("rgb_static",), goal_keys=(), image_size=image_size, **kwargs)
        self.frames = frames

    def __getitem__(self, index: int | tuple[int, int]) -> dict[str, object]:
        sample = super().__getitem__(index)
        row = index[0] if isinstance(index, tuple) else index
        first, clip_end = int(self.frame[row]), int(self.clip_end[row])
        ids = np.minimum(np.arange(first, first + self.frames), clip_end)
        images = self._read(ids, ("rgb_static",))["rgb_static"]
        sample["video"] = torch.stack([self._image(image) for image in images])
        return sample
