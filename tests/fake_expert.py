"""A stand-in for ``susie_bench.experts.calvin.expert`` with the same interface, for collector tests.

It knows two tasks, turn_on_led and turn_off_led, and does them by pressing the button from
above (privileged: it reads the button's position from the env's layout). Its actions
sometimes leave [-1, 1], so the collector's clipping is exercised too.
"""

from __future__ import annotations

import numpy as np

from susie_bench.envs.calvin import geometry as L
from susie_bench.tasks.calvin import task_from_instruction

TASKS = ("turn_on_led", "turn_off_led")
ABOVE_Z, PRESS_Z = 0.53, 0.452


class PreconditionError(ValueError):
    pass


def symbolic_state(env) -> dict:
    return {"led": env._led}


def feasible_tasks(env) -> list[str]:
    return ["turn_off_led" if env._led else "turn_on_led"]


class ScriptedAgent:
    def __init__(self, seed: int | None = None, variation: bool = False):
        self.rng = np.random.default_rng(seed)
        self.variation = variation
        self.env = None
        self.phase = "done"

    def attach(self, env) -> None:
        self.env = env

    def reset(self, instruction: str) -> None:
        task = task_from_instruction(instruction)
        if task not in TASKS:
            raise ValueError(f"fake expert cannot do {task}")
        if task not in feasible_tasks(self.env):
            raise PreconditionError(f"{task}: the LED is already in that state")
        self.phase, self.steps = "above", 0
        self.jitter = self.rng.uniform(-0.004, 0.004, 2) if self.variation else np.zeros(2)

    @property
    def done(self) -> bool:
        return self.phase == "done"

    def act(self, obs) -> np.ndarray:
        self.steps += 1
        x, y = self.env.layout.button_x + self.jitter[0], L.BUTTON_Y + self.jitter[1]
        tcp = obs["robot_obs"][:3]
        target = {"above": (x, y, ABOVE_Z), "press": (x, y, PRESS_Z), "lift": (x, y, ABOVE_Z)}.get(self.phase, tcp)
        err = np.asarray(target) - tcp
        if self.phase == "above" and np.abs(err).max() < 0.006:
            self.phase = "press"
        elif self.phase == "press" and (obs["scene_obs"][2] > 0.012 or self.steps > 80):
            self.phase = "lift"
        elif self.phase == "lift" and np.abs(err).max() < 0.01:
            self.phase = "done"
        action = np.zeros(7)
        action[:3] = 0.6 * err / 0.02  # unclipped: the collector clips it, as the env does
        action[6] = -1.0
        return action
