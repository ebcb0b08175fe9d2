"""CALVIN's long-horizon evaluation (``susie-bench run``).

>>> from susie_bench.evaluation import evaluate
>>> result = evaluate("random", "calvin-D", num_chains=10, out_dir="results/random")  # doctest: +SKIP
>>> result.chain_sr  # doctest: +SKIP
{'1': 0.0, '2': 0.0, '3': 0.0, '4': 0.0, '5': 0.0}

An output directory holds ``results.json`` (CALVIN's ``avg_seq_len``, ``chain_sr``,
``task_info``, the run's settings and versions, ``complete``) and ``chains.jsonl`` (one record
per finished chain); ``evaluate(..., resume=True)`` continues a killed run from them.

``evaluate_single_task(agent, env, episodes, tasks=TABLE_3_TASKS)`` runs the per-task protocol
of SuSIE's Table 3 on the same machinery: each episode a chain of one instruction, its results
per task (``success_rates``, ``task_info``, ``average_success_rate``).
``evaluate_single_task(agent, "widowx-A")`` runs the real-world protocol in a WidowX scene: its
tasks, 10 fixed trials each, 120 steps per trial (SuSIE's Tables 2-4).
"""

from susie_bench.evaluation.chain_runner import CHAIN_SEED_RULE, ChainSeeds
from susie_bench.evaluation.errors import AgentBuildError, AgentError, EvaluationError, RunConfigError, WorkerError
from susie_bench.evaluation.harness import EvalOptions, EvaluationResult, evaluate, evaluate_single_task, resolve_env_id
from susie_bench.evaluation.protocols import TABLE_3_TASKS
from susie_bench.evaluation.metrics import summarize
from susie_bench.evaluation.rundir import CHAINS_FILE, RESULTS_FILE

__all__ = [
    "CHAINS_FILE",
    "CHAIN_SEED_RULE",
    "RESULTS_FILE",
    "AgentBuildError",
    "AgentError",
    "ChainSeeds",
    "EvalOptions",
    "EvaluationError",
    "EvaluationResult",
    "RunConfigError",
    "TABLE_3_TASKS",
    "WorkerError",
    "evaluate",
    "evaluate_single_task",
    "resolve_env_id",
    "summarize",
]
