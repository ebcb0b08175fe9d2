"""Pictures of an agent's subgoals: strips per instruction of a run, and a grid of all tasks.

``susie-bench run ... --subgoals K`` films, in a sense, the first K chains' plans: for every
instruction of those chains a PNG ``OUT/subgoals/chain_XXXX_<n>_<task>.png`` with one strip
per subgoal the agent made (the agent's :meth:`new_subgoal` hook, see
:mod:`susie_bench.agents.base`): the frame it was made from | the subgoal | the frame actually
reached :data:`REACHED_AFTER` steps later (or when the instruction ended, if sooner).

``susie-bench subgoals CHECKPOINT --env calvin-D`` draws :func:`task_grid`: one start state
and a subgoal for each of CALVIN's 34 tasks' evaluation instructions, labelled; with
``--env widowx-B`` each of the scene's tasks at its trial 0 and three subgoals of its instruction.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from susie_bench.data.images import labelled_grid, write_png
from susie_bench.envs import env_scene, is_widowx_env, resolve_env_id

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
              image_guidance: float | None = None, device: str = "cpu", batch: int = 8, samples: int = 3) -> Path:
    """A PNG of the model's subgoals for every task's evaluation instruction; returns its path
    (default ``subgoals_<scene>.png`` beside the checkpoint). In CALVIN: one start state (the
    first evaluation chain's, laid out with ``seed``) and a subgoal per task of the 34. In a
    WidowX scene: a row per task of the scene, its trial 0 and ``samples`` subgoals (seeds
    ``seed``, ``seed + 1``, ...) of its instruction."""
    import torch

    from susie_bench.models.preprocess import frames_to_batch
    from susie_bench.models.subgoal import SubgoalModel

    model = SubgoalModel.from_pretrained(checkpoint, device)
    env_id = resolve_env_id(env_id)
    scene = env_scene(env_id)
    if is_widowx_env(env_id):
        frames, sentences, seeds, rows_of = _widowx_starts(env_id, scene, seed, samples)
    else:
        frames, sentences, seeds, rows_of = _calvin_start(env_id, scene, seed)
    subgoals = []
    for k in range(0, len(sentences), batch):
        chunk = range(k, min(k + batch, len(sentences)))
        generators = [torch.Generator().manual_seed(seeds[j]) for j in chunk]
        images = frames_to_batch([frames[j] for j in chunk], model.config.image_size)
        made = model.sample(images.to(model.device), [sentences[j] for j in chunk], generators, steps,
                            text_guidance, image_guidance)
        subgoals += list(made.permute(0, 2, 3, 1).cpu().numpy())
    rows, labels = rows_of(subgoals)
    config = model.config
    header = (f"{Path(checkpoint).name}: DDIM {steps or config.num_inference_steps} steps, text guidance "
              f"{config.text_guidance if text_guidance is None else text_guidance}, image guidance "
              f"{config.image_guidance if image_guidance is None else image_guidance}, seed {seed}")
    path = Path(out) if out is not None else Path(checkpoint).parent / f"subgoals_{scene}.png"
    write_png(path, labelled_grid(rows, TILE, labels, header=header))
    return path


def _calvin_start(env_id: str, scene: str, seed: int):
    """One start state for all 34 tasks: (frames, sentences, sampler seeds, rows of the subgoals)."""
    import gymnasium as gym

    from susie_bench.tasks import calvin

    state, _ = calvin.eval_sequences(1)[0]
    env = gym.make(env_id, obs_mode="rgb")
    try:
        obs, _ = env.reset(seed=seed, options=calvin.initial_obs(state, scene, np.random.default_rng(seed)))
    finally:
        env.close()
    frame = obs["rgb_static"]
    phrasings = calvin.instructions("eval")
    tasks = [task.name for task in calvin.TASKS]

    def rows_of(subgoals):
        columns, cells, names = 6, [frame, *subgoals], [f"start ({scene})", *tasks]
        return ([cells[i:i + columns] for i in range(0, len(cells), columns)],
                [names[i:i + columns] for i in range(0, len(names), columns)])

    return [frame] * len(tasks), [phrasings[t][0] for t in tasks], [seed * 1000 + j for j in range(len(tasks))], rows_of


def _widowx_starts(env_id: str, scene: str, seed: int, samples: int):
    """Each of the scene's tasks at its trial 0, ``samples`` times (seeds ``seed``, ``seed + 1``,
    ...): (frames, sentences, sampler seeds, rows of the subgoals)."""
    import gymnasium as gym

    from susie_bench.tasks import widowx

    tasks = widowx.scene_tasks(scene)
    env = gym.make(env_id, obs_mode="rgb")
    starts = []
    try:
        for task in tasks:
            obs, _ = env.reset(options=widowx.initial_obs(widowx.trial_start(task, 0), scene))
            starts.append(obs["rgb_static"])
    finally:
        env.close()
    sentences = [widowx.TASKS_BY_NAME[task].instruction_eval for task in tasks]

    def rows_of(subgoals):
        rows = [[start, *subgoals[i * samples:(i + 1) * samples]] for i, start in enumerate(starts)]
        labels = [[f"{task}, trial 0", *(f"subgoal {j + 1}" for j in range(samples))] for task in tasks]
        return rows, labels

    return ([start for start in starts for _ in range(samples)],
            [sentence for sentence in sentences for _ in range(samples)],
            [seed + j for _ in tasks for j in range(samples)], rows_of)
