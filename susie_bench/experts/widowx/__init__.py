"""The scripted expert for the WidowX scenes' tasks (the paper's real-world scenes and the
bridge-like training scenes).

- :mod:`~susie_bench.experts.widowx.hand_geometry`: the gripper's shape and orientation, where each
  object can be held, the wells the gripper must fit inside and the obstacles it keeps clear of;
- :mod:`~susie_bench.experts.widowx.motions`: the motion primitives the scripts are made of
  (:class:`~susie_bench.experts.widowx.motions.WidowXMotions`: moves, routes past the scenery,
  grasp planning, picking up);
- :mod:`~susie_bench.experts.widowx.expert`: :class:`WidowXExpert` (the agent protocol), the
  pick-and-place and push scripts, and the rollout :func:`run_task`.
"""

from susie_bench.experts.widowx.expert import ExpertRefused, WidowXExpert, run_task

__all__ = ["ExpertRefused", "WidowXExpert", "run_task"]
