"""Pictures of an agent's subgoals: strips per instruction of a run, and a grid of all tasks.

``susie-bench run ... --subgoals K`` films, in a sense, the first K chains' plans: for every
instruction of those chains a PNG ``OUT/subgoals/chain_XXXX_<n>_<task>.png`` with one strip
per subgoal the agent made (the agent's :meth:`new_subgoal` hook, see
:mod:`susie_bench.agents.base`): the frame it was made from | the subgoal | the frame actually
reached :data:`REACHED_AFTER` steps later (or when the instruction ended, if sooner).

``susie-bench subgoals CHECKPOINT --env calvin-D`` draws :func:`task_grid`: one start state
and a subgoal for each of CALVIN's 34 tasks' evaluation instructions, labelled.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from susie_bench.data.images import labelled_grid, write_png
from susie_bench.envs import env_scene, resolve_env_id

SUBGOALS_DIR = "subgoals"
REACHED_AFTER = 20  # SuSIE's k on CALVIN: a subgoal shows the scene this many steps ahead
TILE = 192


@dataclass
class _Entry:
    made_at: int  # the step of the instruction the subgoal was made at
    frame: np.ndarray
    subgoal: np.ndarray
    reached: np.ndarray | None = None
    reached_at: int | None = None


class SubgoalStrips:
    """One chain's subgoal pictures, one PNG per instruction, written when it ends."""

    def __init__(self, directory: str | os.PathLike, stem: str):
        self.directory, self.stem = Path(directory), stem
        self._entries: list[_Entry] = []
        self._name = self._caption = ""
        self._last: tuple[np.ndarray, int] | None = None

    def begin(self, number: int, task: str, caption: str) -> None:
        """A new instruction (``number`` counts from 0) starts."""
        self._entries, self._last = [], None
        self._name, self._caption = f"{self.stem}_{number + 1}_{task}.png", caption

    def add(self, frame: np.ndarray, subgoal: np.ndarray, step: int) -> None:
        """The agent made ``subgoal`` from ``frame``, the observation after ``step`` steps."""
        self._entries.append(_Entry(step, np.array(frame, copy=True), np.asarray(subgoal, dtype=np.uint8)))

    def observe(self, frame: np.ndarray, step: int) -> None:
        """The observation after ``step`` steps of the instruction."""
        self._last = (frame, step)
        for entry in self._entries:
            if entry.reached is None and step - entry.made_at >= REACHED_AFTER:
                entry.reached, entry.reached_at = np.array(frame, copy=True), step

    def end(self, outcome: str) -> Path | None:
        """The instruction ended (``outcome`` heads the picture): write its PNG, if it has subgoals."""
        if not self._entries:
            return None
        rows, labels = [], []
        for entry in self._entries:
            reached, at, note = entry.reached, entry.reached_at, ""
            if reached is None:  # the instruction ended first
                reached, at = self._last if self._last is not None else (entry.frame, entry.made_at)
                note = " (end)"
            rows.append([entry.frame, entry.subgoal, reached])
            labels.append([f"step {entry.made_at}", "subgoal", f"step {at}{note}"])
        path = self.directory / self._name
        write_png(path, labelled_grid(rows, TILE, labels, header=f"{self._caption}: {outcome}"))
        self._entries = []
        return path


def task_grid(checkpoint: str | os.PathLike, env_id: str = "calvin-D", out: str | os.PathLike | None = None,
              seed: int = 0, steps: int | None = None, text_guidance: float | None = None,
              image_guidance: float | None = None, device: str = "cpu", batch: int = 8) -> Path:
    """A PNG of one start state (CALVIN's first evaluation chain's, laid out with ``seed``) and
    the model's subgoal for every task's evaluation instruction; returns its path (default
    ``subgoals_<env>.png`` beside the checkpoint)."""
    import gymnasium as gym
    import torch

    from susie_bench.models.preprocess import frames_to_batch
    from susie_bench.models.subgoal import SubgoalModel
    from susie_bench.tasks import calvin

    model = SubgoalModel.from_pretrained(checkpoint, device)
    env_id = resolve_env_id(env_id)
    state, _ = calvin.eval_sequences(1)[0]
    env = gym.make(env_id, obs_mode="rgb")
    try:
        start = calvin.initial_obs(state, env_scene(env_id), np.random.default_rng(seed))
        obs, _ = env.reset(seed=seed, options=start)
    finally:
        env.close()
    frame = obs["rgb_static"]
    phrasings = calvin.instructions("eval")
    tasks = [task.name for task in calvin.TASKS]
    sentences = [phrasings[t][0] for t in tasks]
    images = frames_to_batch([frame] * len(tasks), model.config.image_size)
    subgoals = []
    for k in range(0, len(tasks), batch):
        generators = [torch.Generator().manual_seed(seed * 1000 + j) for j in range(k, min(k + batch, len(tasks)))]
        made = model.sample(images[k:k + batch].to(model.device), sentences[k:k + batch], generators, steps,
                            text_guidance, image_guidance)
        subgoals += list(made.permute(0, 2, 3, 1).cpu().numpy())
    columns = 6
    cells = [frame, *subgoals]
    names = [f"start ({env_scene(env_id)})", *tasks]
    rows = [cells[i:i + columns] for i in range(0, len(cells), columns)]
    labels = [names[i:i + columns] for i in range(0, len(names), columns)]
    config = model.config
    header = (f"{Path(checkpoint).name}: DDIM {steps or config.num_inference_steps} steps, text guidance "
              f"{config.text_guidance if text_guidance is None else text_guidance}, image guidance "
              f"{config.image_guidance if image_guidance is None else image_guidance}, seed {seed}")
    path = Path(out) if out is not None else Path(checkpoint).parent / f"subgoals_{env_scene(env_id)}.png"
    write_png(path, labelled_grid(rows, TILE, labels, header=header))
    return path
