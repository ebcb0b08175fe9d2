"""The SuSIE paper's nine real-world tasks in the WidowX scenes, and their ten-trial protocol.

A task suite for :mod:`susie_bench.evaluation` (``susie-bench run --env widowx-A ...``):

- :data:`TASKS` (the paper's order) and :data:`TASKS_BY_NAME`: each :class:`Task` has its
  scene, the paper's row label, success test ``task.success(start_info, info)`` and sentences;
  :func:`scene_tasks` lists a scene's tasks.
- :func:`instructions`: the paper's phrasings (``"eval"``), paraphrases (``"train"``) or a file.
- :func:`trial_start` / :func:`trial_layout`: trial ``k`` of a task, a fixed placement of the
  scene's objects (:data:`TRIALS_PER_TASK` = 10 trials, :data:`TRIAL_STEPS` = 120 steps each);
  :func:`initial_obs` turns a trial start into ``env.reset`` options.

There is no chained evaluation: the real-world protocol runs one instruction per trial.
"""

from susie_bench.tasks.widowx.success import MovedBy, MovedPast, PlacedIn
from susie_bench.tasks.widowx.tasks import (
    SCENE_NAMES,
    TASK_NAMES,
    TASKS,
    TASKS_BY_NAME,
    Task,
    get_task,
    instructions,
    scene_tasks,
)
from susie_bench.tasks.widowx.trials import (
    CARROT_IN_POT_TRIALS,
    TRIAL_STEPS,
    TRIALS_PER_TASK,
    check_trial_tasks,
    initial_obs,
    trial_layout,
    trial_start,
)

__all__ = [
    "CARROT_IN_POT_TRIALS", "MovedBy", "MovedPast", "PlacedIn", "SCENE_NAMES", "TASKS", "TASKS_BY_NAME", "TASK_NAMES",
    "TRIALS_PER_TASK", "TRIAL_STEPS", "Task", "check_trial_tasks", "get_task", "initial_obs", "instructions",
    "scene_tasks", "trial_layout", "trial_start",
]
