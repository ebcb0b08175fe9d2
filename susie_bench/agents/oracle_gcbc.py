"""Oracle GCBC: the goal-conditioned policy given, as its goal, an image of the scene with the
instruction completed (computed by running the scripted expert on the env's own simulation and
putting it back: the only privileged step), in CALVIN or, with a policy trained on bridge-like
data, in the WidowX scenes."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch

from susie_bench.agents.base import InstructionRefused, Observation
from susie_bench.agents.policy_agent import DiffusionPolicyAgent
from susie_bench.models.preprocess import frames_to_batch
from susie_bench.experts.calvin import oracle as calvin_oracle
from susie_bench.experts.widowx import oracle as widowx_oracle
from susie_bench.experts.widowx.expert import task_from_instruction as widowx_task
from susie_bench.tasks.calvin.language import task_from_instruction


class OracleGCBCAgent(DiffusionPolicyAgent):
    """``--agent oracle-gcbc``: options as LCBC's, default checkpoint ``oracle-gcbc-cpu``."""

    conditioning = "goal"
    default_checkpoint = "oracle-gcbc-cpu"

    def attach(self, env: Any, slot: int = 0) -> None:
        self._slot(slot)["env"] = env

    def reset(self, instruction: str, slot: int = 0) -> None:
        super().reset(instruction, slot)
        state = self._slot(slot)
        if state.get("env") is None:
            raise RuntimeError("oracle-gcbc needs the env (attach) to make its goal image")
        env = state["env"]
        try:
            if self.action_convention == "bridge":  # a WidowX scene (the harness checked the env)
                task = widowx_task(instruction, env)
                goal = widowx_oracle.oracle_goal(env, task)
            else:
                task = task_from_instruction(instruction)
                goal = calvin_oracle.oracle_goal(env, task)
        except (calvin_oracle.PreconditionError, RuntimeError) as e:
            raise InstructionRefused(f"no oracle goal image for {getattr(task, 'name', task)}: {e}") from None
        state["goal"] = frames_to_batch([goal], self.policy.config.image_size)[0]

    def _condition(self, observations: Sequence[Observation], slots: Sequence[int]) -> dict[str, torch.Tensor]:
        return {"goal_rgb_static": torch.stack([self._slot(s)["goal"] for s in slots])}
