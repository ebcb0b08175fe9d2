"""The scripted expert for the 34 CALVIN tasks, and the oracle goal images it renders.

- :mod:`~susie_bench.experts.calvin.symbolic`: the symbolic state of the simulator's physical
  state, and the tasks feasible from it;
- :mod:`~susie_bench.experts.calvin.motions`: the motion primitives the scripts are made of
  (:class:`~susie_bench.experts.calvin.motions.CalvinMotions`: moving, gripping, getting clear,
  grasping, letting go);
- :mod:`~susie_bench.experts.calvin.expert`: :class:`ScriptedAgent` (the agent protocol), one
  script per kind of task, and the rollouts :func:`start_for_task` and :func:`run_task`;
- :mod:`~susie_bench.experts.calvin.oracle`: what the scene looks like once the expert has done
  a task (the oracle goal images).
"""

from susie_bench.experts.calvin.expert import ScriptedAgent, run_task, start_for_task
from susie_bench.experts.calvin.symbolic import PreconditionError, feasible_tasks, symbolic_state

__all__ = ["PreconditionError", "ScriptedAgent", "feasible_tasks", "run_task", "start_for_task", "symbolic_state"]
