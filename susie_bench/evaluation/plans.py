"""Clips of an agent's video plans beside what the robot then did (UniPi's).

``susie-bench run ... --plans K``: for every instruction of the first K chains an mp4
``OUT/plans/chain_XXXX_<n>_<task>.mp4`` that plays, for each plan the agent made (its
:meth:`new_plan` hook, see :mod:`susie_bench.agents.base`), the generated frames on the left
and the real frames of the same steps on the right, so temporal inconsistency in the generated
clips, and where execution drifts from them, can be seen. A plan cut short by the instruction's
end shows its last real frame for the rest.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from susie_bench.evaluation.video import GREY, ChainVideo

PLANS_DIR = "plans"
FRAME_REPEAT = 6  # each plan frame stays 6 video frames (5 per second at the videos' 30 fps)
GAP = 4  # white pixels between the generated and the real frame


@dataclass
class _Entry:
    made_at: int  # the step of the instruction the plan was made at
    plan: np.ndarray  # (H, S, S, 3)
    real: list[np.ndarray] = field(default_factory=list)  # the frames at steps made_at, made_at + 1, ...


def side_by_side(generated: np.ndarray, real: np.ndarray) -> np.ndarray:
    """The generated frame (nearest-neighbour scaled to the real frame's size) | the real frame."""
    height, width = real.shape[:2]
    left = cv2.resize(np.asarray(generated, dtype=np.uint8), (width, height), interpolation=cv2.INTER_NEAREST)
    canvas = np.full((height, 2 * width + GAP, 3), 255, np.uint8)
    canvas[:, :width], canvas[:, width + GAP:] = left, real
    return canvas


class PlanClips:
    """One chain's plan videos, one mp4 per instruction, written when it ends (the same calls as
    :class:`~susie_bench.evaluation.subgoals.SubgoalStrips`)."""

    def __init__(self, directory: str | os.PathLike, stem: str):
        self.directory, self.stem = Path(directory), stem
        self._entries: list[_Entry] = []
        self._name = self._caption = ""

    def begin(self, number: int, task: str, caption: str) -> None:
        """A new instruction (``number`` counts from 0) starts."""
        self._entries = []
        self._name, self._caption = f"{self.stem}_{number + 1}_{task}.mp4", caption

    def add(self, frame: np.ndarray, plan: np.ndarray, step: int) -> None:
        """The agent made ``plan`` (H frames) from ``frame``, the observation after ``step`` steps."""
        plan = np.asarray(plan, dtype=np.uint8)
        if plan.ndim != 4 or plan.shape[-1] != 3:
            raise ValueError(f"a plan is uint8 frames (H, S, S, 3), got {plan.shape}")
        self._entries.append(_Entry(step, plan, [np.array(frame, copy=True)]))

    def observe(self, frame: np.ndarray, step: int) -> None:
        """The observation after ``step`` steps of the instruction."""
        for entry in self._entries:
            if len(entry.real) < len(entry.plan):
                entry.real.append(np.array(frame, copy=True))

    def end(self, outcome: str) -> Path | None:
        """The instruction ended (``outcome`` closes every caption): write its mp4, if it has plans."""
        if not self._entries:
            return None
        path = self.directory / self._name
        video = ChainVideo(path)
        try:
            for n, entry in enumerate(self._entries):
                for k, generated in enumerate(entry.plan):
                    real = entry.real[min(k, len(entry.real) - 1)]
                    note = "" if k < len(entry.real) else " (ended)"
                    status = (f"plan {n + 1}/{len(self._entries)} from step {entry.made_at}: generated | real, "
                              f"frame {k}{note}; {outcome}")
                    video.add(side_by_side(generated, real), self._caption, status, GREY, FRAME_REPEAT)
        except BaseException:
            video.abort()
            raise
        video.close()
        self._entries = []
        return path
