"""The scripted expert, its symbolic-state reader, the harness's attach hook, oracle goals."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import susie_bench  # noqa: F401
from susie_bench.envs.calvin import geometry as L
from susie_bench.agents.registry import make_agent
from susie_bench.experts.calvin import (
    PreconditionError,
    ScriptedAgent,
    feasible_tasks,
    run_task,
    start_for_task,
    symbolic_state,
)
from susie_bench.evaluation import evaluate
from susie_bench.tasks.calvin import TASKS, TASK_NAMES, applicable, eval_sequences, initial_obs

from test_evaluation import FAKE_ENV, FAKE_SUITE


def _env(scene: str = "D", obs_mode: str = "state"):
    return gym.make(f"susie_bench/Calvin{scene}-v0", obs_mode=obs_mode).unwrapped


@pytest.fixture(scope="module")
def env_d():
    env = _env("D")
    yield env
    env.close()


def _start(env, task: str, seed: int = 0) -> ScriptedAgent:
    """Reset ``env`` to a start from which ``task`` can run; the expert does any prefix."""
    rng = np.random.default_rng(seed)
    state, prefix = start_for_task(task, rng)
    env.reset(seed=seed, options=initial_obs(state, env.layout.name, rng))
    agent = ScriptedAgent(seed=seed)
    for step in prefix:
        assert run_task(env, agent, step)[0], f"prefix {step} of {task} failed"
    return agent


def test_registered_by_name_with_state_observations():
    agent = make_agent("scripted", seed=3, variation=True)
    assert isinstance(agent, ScriptedAgent) and agent.obs_mode == "state" and agent.done


def test_every_bundled_phrasing_names_its_task(env_d):
    env_d.reset(seed=0)
    agent = ScriptedAgent()
    agent.attach(env_d)
    for task in TASKS:
        for sentence in (*task.instructions_train, task.instruction_eval):
            try:
                agent.reset(sentence)
            except PreconditionError as error:
                assert str(error).startswith(task.name), (sentence, error)
            else:
                assert agent.task == task.name, sentence


def test_unknown_instruction_is_a_plain_value_error(env_d):
    agent = ScriptedAgent()
    agent.attach(env_d)
    with pytest.raises(ValueError) as info:
        agent.reset("juggle the blocks")
    assert not isinstance(info.value, PreconditionError)


def test_reset_needs_the_env():
    with pytest.raises(RuntimeError, match="attach"):
        ScriptedAgent().reset(TASKS[14].instruction_eval)


def test_infeasible_task_raises_precondition_error(env_d):
    state, _ = eval_sequences(1000)[0]  # drawer open, nothing grasped
    env_d.reset(options=initial_obs(state, "D", np.random.default_rng(0)))
    agent = ScriptedAgent()
    agent.attach(env_d)
    for task in ("open_drawer", "place_in_slider", "stack_block", "unstack_block", "lift_red_block_drawer"):
        with pytest.raises(PreconditionError, match=task):
            agent.reset(next(t for t in TASKS if t.name == task).instruction_eval)
    assert set(feasible_tasks(env_d)) == {t for t in TASK_NAMES if applicable(t, state)}


@pytest.mark.parametrize("scene", ["A", "B", "C", "D"])
def test_symbolic_state_of_every_chain_start(scene):
    env = _env(scene)
    for i, (state, _) in enumerate(eval_sequences(1000)[:120]):
        env.reset(options=initial_obs(state, scene, np.random.default_rng(i)))
        assert symbolic_state(env) == state, i
    env.close()


@pytest.mark.parametrize("task", [
    "open_drawer", "move_slider_left", "turn_on_led", "turn_on_lightbulb", "place_in_drawer",
    "rotate_red_block_left", "push_blue_block_right", "stack_block",
])
def test_expert_does_representative_tasks_in_d(env_d, task):
    agent = _start(env_d, task)  # place_in_drawer and stack_block: lift_*_table first
    success, steps = run_task(env_d, agent, task)
    assert success, f"{task} not done in {steps} steps"


@pytest.mark.parametrize("scene, task", [
    ("A", "rotate_pink_block_left"),  # the small cube, turned in the hand
    ("B", "lift_blue_block_slider"),  # shelf spots at the edge of the arm's reach
    ("C", "lift_red_block_slider"),
    ("B", "place_in_slider"),
])
def test_expert_does_the_hard_cases_in_other_scenes(scene, task):
    env = _env(scene)
    for seed in range(3):
        agent = _start(env, task, seed)
        assert run_task(env, agent, task)[0], (scene, task, seed)
    env.close()


def test_push_into_drawer_from_the_desk_edge(env_d):
    from conftest import scene_obs

    obs = scene_obs(red=(env_d.layout.drawer_x, L.DESK_Y[0] + 0.025), blue=(-0.25, 0.09), pink=(0.07, 0.09),
                    drawer=0.22)
    obs[6 + 6 + 2] = obs[6 + 12 + 2] = L.SLIDER_REST_Z  # blue and pink on the shelf
    env_d.reset(seed=0, options={"scene_obs": obs})
    assert run_task(env_d, ScriptedAgent(), "push_into_drawer")[0]


def test_shelf_block_out_of_reach_is_refused(env_d):
    state, _ = eval_sequences(1000)[0]  # door left: the right half of the shelf is open
    obs = initial_obs(state, "D", np.random.default_rng(0))
    pink = 6 + 6 * 2
    obs["scene_obs"][pink] = env_d.layout.slider_x[1] - 0.03  # against the right side wall
    env_d.reset(options=obs)
    agent = ScriptedAgent()
    agent.attach(env_d)
    with pytest.raises(PreconditionError, match="reach"):
        agent.reset(next(t for t in TASKS if t.name == "lift_pink_block_slider").instruction_eval)
    assert "lift_pink_block_slider" not in feasible_tasks(env_d)


def test_lift_then_place_updates_the_symbolic_state(env_d):
    agent = _start(env_d, "place_in_drawer")
    assert symbolic_state(env_d)["grasped"] == 1
    assert run_task(env_d, agent, "place_in_drawer")[0]
    state = symbolic_state(env_d)
    assert state["grasped"] == 0 and "drawer" in state.values()


def test_variation_changes_the_trajectory(env_d):
    def actions(agent: ScriptedAgent) -> np.ndarray:
        _start(env_d, "open_drawer", seed=1)
        agent.attach(env_d)
        agent.reset(TASKS[14].instruction_eval)
        obs = {"robot_obs": env_d._robot_obs()}
        out = []
        for _ in range(40):
            action = agent.act(obs)
            obs, *_ = env_d.step(action)
            out.append(action)
        return np.array(out)

    plain = actions(ScriptedAgent(seed=0))
    np.testing.assert_array_equal(plain, actions(ScriptedAgent(seed=5)))
    varied = actions(ScriptedAgent(seed=1, variation=True))
    np.testing.assert_array_equal(varied, actions(ScriptedAgent(seed=1, variation=True)))
    assert not np.array_equal(plain, varied)
    assert not np.array_equal(varied, actions(ScriptedAgent(seed=2, variation=True)))


class _AttachRecorder:
    obs_mode = "state"

    def __init__(self):
        self.calls: list[str] = []

    def attach(self, env):
        assert env is env.unwrapped
        self.calls.append("attach")

    def seed(self, seed):
        self.calls.append("seed")

    def reset(self, instruction):
        self.calls.append("reset")

    def act(self, obs):
        return np.zeros(7, dtype=np.float32)


def test_harness_attaches_the_unwrapped_env_before_seed_and_reset():
    agent = _AttachRecorder()
    evaluate(agent, FAKE_ENV, num_chains=2, ep_len=3, task_suite=FAKE_SUITE, progress=False)
    assert agent.calls == ["attach", "seed", "reset"] * 2


def test_scripted_agent_through_the_harness():
    result = evaluate("scripted", "calvin-D", num_chains=2, progress=False)
    assert all(record["status"] == "ok" for record in result.chains)
    assert result.avg_seq_len >= 1


def test_oracle_goal_restores_the_env_exactly():
    from susie_bench.experts.calvin.oracle import oracle_goal

    state, tasks = eval_sequences(1000)[0]
    envs, observations = [], []
    for _ in range(2):
        env = _env("D", obs_mode="rgb")
        env.reset(options=initial_obs(state, "D", np.random.default_rng(0)))
        for _ in range(3):
            obs, *_ = env.step(np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.1, -1.0]))
        envs.append(env)
        observations.append(obs)
    goal = oracle_goal(envs[0], tasks[0])
    assert goal.shape == observations[0]["rgb_static"].shape and goal.dtype == np.uint8
    assert np.abs(goal.astype(int) - observations[0]["rgb_static"]).mean() > 1.0
    action = np.array([0.2, 0.1, 0.0, 0.0, 0.0, 0.0, 1.0])
    (obs_a, _, _, _, info_a), (obs_b, _, _, _, info_b) = (env.step(action) for env in envs)
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
    np.testing.assert_array_equal(envs[0].data.qvel, envs[1].data.qvel)
    assert info_a["contacts"] == info_b["contacts"] and info_a["lights"] == info_b["lights"]
    with pytest.raises(PreconditionError):
        oracle_goal(envs[0], "open_drawer")  # the drawer is open already
    for env in envs:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("scene", ["A", "B", "C", "D"])
def test_every_task_succeeds_at_least_95_percent(scene):
    """Over 20 valid starts per task: a start is valid once the expert has done the tasks
    that lead to it (they are measured in their own cells), as in benchmarks/scripted_expert.py."""
    env = _env(scene)
    rates, lost = {}, {}
    for task in TASK_NAMES:
        outcomes, seed = [], 0
        while len(outcomes) < 20 and seed < 25:
            try:
                agent = _start(env, task, seed)
            except AssertionError:  # a prefix task failed
                lost[task] = lost.get(task, 0) + 1
            else:
                outcomes.append(run_task(env, agent, task)[0])
            seed += 1
        rates[task] = sum(outcomes) / max(len(outcomes), 1)
    env.close()
    low = {task: rate for task, rate in rates.items() if rate < 0.95}
    assert not low, low
    assert all(n <= 2 for n in lost.values()), lost
