"""susie_bench: the SuSIE paper (Black et al., ICLR 2024) as an installable benchmark.

Importing the package registers its gymnasium environments (``susie_bench/CalvinA-v0`` ...
``susie_bench/CalvinD-v0``, see :mod:`susie_bench.envs`) and the single-task RL environment
``susie_bench/CalvinTask-v0`` (see :mod:`susie_bench.tasks.calvin.task_env`).
"""

from susie_bench.envs import register_envs as _register_envs
from susie_bench.tasks import register_task_envs as _register_task_envs

__version__ = "0.1.0"

_register_envs()
_register_task_envs()
