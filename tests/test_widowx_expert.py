"""The scripted WidowX expert: every task, through the harness by name, natural variation from
its seed, refusals, the training scenes; the full success-rate check is a slow test."""

from __future__ import annotations

import numpy as np
import pytest

from susie_bench.agents import InstructionRefused, make_agent
from susie_bench.experts.calvin import ScriptedAgent
from susie_bench.experts.widowx import ExpertRefused, WidowXExpert, run_task
from susie_bench.envs.widowx.env import WidowXEnv
from susie_bench.evaluation import evaluate_single_task
from susie_bench.tasks.widowx import bridge
from susie_bench.tasks.widowx import TASKS, TASKS_BY_NAME, TRIAL_STEPS, trial_layout


@pytest.fixture(scope="module")
def envs():
    made = {scene: WidowXEnv(scene, obs_mode="state") for scene in "ABC"}
    yield made
    for env in made.values():
        env.close()


# trial 0 of every task, and a carrot that starts in the pot (trial 1); with and without variation
CASES = [(task.name, 0, k % 2 == 1) for k, task in enumerate(TASKS)] + [("carrot_on_plate", 1, True)]


@pytest.mark.parametrize("task_name, trial, variation", CASES)
def test_expert_does_every_task(envs, task_name, trial, variation):
    task = TASKS_BY_NAME[task_name]
    env = envs[task.scene]
    env.reset(options={"layout": trial_layout(task_name, trial)})
    ok, steps = run_task(env, WidowXExpert(seed=trial, variation=variation), task, TRIAL_STEPS,
                         instruction=task.instruction_eval)
    assert ok, f"{task_name} trial {trial} not done in {TRIAL_STEPS} steps"


def test_scripted_by_name_is_the_widowx_expert_in_a_widowx_scene(envs):
    agent = make_agent("scripted", seed=1)
    assert isinstance(agent, ScriptedAgent) and agent.obs_mode == "state"
    env = envs["C"]
    env.reset(options={"layout": trial_layout("crayon_in_bowl", 0)})
    agent.attach(env)
    agent.seed(5)
    agent.reset("put the crayon in the wooden bowl")
    assert agent.task == "crayon_in_bowl" and not agent.done
    result = evaluate_single_task("scripted", "widowx-C", episodes=1, tasks=("crayon_in_bowl", "bowl_to_top"),
                                  progress=False)
    assert result.success_rates == {"crayon_in_bowl": 1.0, "bowl_to_top": 1.0}


def _actions(env, seed: int, variation: bool, steps: int = 25) -> np.ndarray:
    env.reset(options={"layout": trial_layout("pepper_in_bowl", 0)})
    expert = WidowXExpert(seed=seed, variation=variation)
    expert.attach(env)
    expert.reset("put the yellow bell pepper in the ceramic bowl")
    out = []
    for _ in range(steps):
        action = expert.act()
        out.append(action)
        env.step(action)
    return np.array(out)


def test_natural_variation_comes_from_the_seed(envs):
    env = envs["B"]
    first, again, other = (_actions(env, seed, True) for seed in (3, 3, 4))
    assert np.array_equal(first, again)  # the same seed, the same demonstration
    assert not np.allclose(first, other, atol=1e-3)
    plain = [_actions(env, seed, False) for seed in (3, 4)]
    assert np.array_equal(*plain)  # without variation the seed does not matter
    assert first.dtype == np.float32 and np.all(np.abs(first[:, :3]) <= 0.05 + 1e-6)


def test_refuses_what_it_cannot_do(envs):
    env = envs["B"]
    env.reset(options={"layout": trial_layout("pepper_in_pot", 0)})
    expert = WidowXExpert()
    with pytest.raises(RuntimeError, match="attach"):
        expert.reset("put the yellow bell pepper in the orange pot")
    expert.attach(env)
    with pytest.raises(ExpertRefused, match="no crayon, wooden_bowl") as refused:
        expert.reset("put the crayon in the wooden bowl")  # scene C's task, asked in scene B
    assert isinstance(refused.value, InstructionRefused)
    with pytest.raises(ExpertRefused, match="does not know"):
        expert.reset("juggle the pepper")
    result = evaluate_single_task("scripted", "widowx-B", episodes=1, tasks=("pepper_in_pot",), ep_len=2,
                                  instructions=_file_with("pepper_in_pot", "put the spoon in the wooden bowl"),
                                  progress=False)
    record = result.chains[0]["subtasks"][0]
    assert "refused" in record and not record["success"]


def _file_with(task: str, sentence: str) -> str:
    import json
    import tempfile

    handle = tempfile.NamedTemporaryFile("w", suffix=".json", delete=False)
    json.dump({task: [sentence]}, handle)
    handle.close()
    return handle.name


@pytest.mark.parametrize("scene", ["bridge-0", "bridge-1", "bridge-3"])  # a sink, a stove, a table
def test_expert_in_the_training_scenes(scene):
    env = WidowXEnv(scene, obs_mode="state")
    done = 0
    try:
        for k in range(2):
            rng = np.random.default_rng([7, k])
            _, info = env.reset(seed=k)
            task, sentence = bridge.sample_task(env.scene, info, rng)
            expert = WidowXExpert(seed=k, variation=True)
            ok, _ = run_task(env, expert, task, 120, instruction=sentence)  # the expert parses its phrasing
            done += ok
    finally:
        env.close()
    assert done == 2


@pytest.mark.slow
def test_expert_success_is_at_least_90_percent_per_task():
    """Each task's 10 protocol trials and 50 random placements, with and without variation
    (what benchmarks/widowx_expert.py prints)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from widowx_expert import task_rates

    for task in TASKS:
        for variation in (False, True):
            result = task_rates(task.name, 50, variation)
            (trials, n_trials), (randoms, n_random) = result["trials"], result["random"]
            assert trials >= 0.9 * n_trials and randoms >= 0.9 * n_random, result
