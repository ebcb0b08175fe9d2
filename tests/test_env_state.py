"""Exact state: ``get_state()`` and ``reset(options={"state": ...})`` of CalvinEnv and WidowXEnv.

A state taken from one env and restored in a *fresh* one must give the same observations (images
included), ``info`` and ``get_state()``, bit for bit, then and at every step after, and a
privileged agent planning in such a restored shadow env must act as it does on the real env
(that is how a policy server serves the scripted expert).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from susie_bench.experts.calvin import ScriptedAgent
from susie_bench.envs.calvin.env import BUTTON_PRESSED, CalvinEnv
from susie_bench.envs.widowx.env import WidowXEnv
from susie_bench.tasks.calvin import get_task

SMALL = {"static_size": 40, "gripper_size": 24}  # CALVIN camera sizes: images, but cheap ones


def _calvin(obs_mode: str = "state", scene: str = "D") -> CalvinEnv:
    return CalvinEnv(scene, obs_mode=obs_mode, **SMALL)


def _widowx(obs_mode: str = "state") -> WidowXEnv:
    return WidowXEnv("A", obs_mode=obs_mode, image_size=40)


def _assert_same(a: Any, b: Any, where: str = "") -> None:
    """Equal to the bit: dicts key by key, arrays with np.array_equal, the rest with ==."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert np.array_equal(a, b), where
    else:
        assert type(a) is type(b) and a == b, (where, a, b)


def _calvin_start_with_the_led_on(env: CalvinEnv) -> None:
    """A seeded random start of scene D with the LED on (a fresh env's LED is off, so a state
    that lost it would show)."""
    obs, _ = env.reset(seed=3)
    scene = obs["scene_obs"].copy()
    scene[5] = 1
    env.reset(seed=3, options={"scene_obs": scene})


@pytest.mark.parametrize("which", ["calvin", "widowx"])
def test_a_fresh_env_restored_from_a_state_goes_on_identically(which):
    make = _calvin if which == "calvin" else _widowx
    first, second = make("rgb"), make("rgb")
    rng = np.random.default_rng(11)
    space = first.action_space
    actions = rng.uniform(space.low, space.high, (60, 7))
    if which == "calvin":
        _calvin_start_with_the_led_on(first)
    else:
        first.reset(seed=3)
    for action in actions[:30]:
        first.step(action)
    state = first.get_state()
    obs_then, info_then = first._observation(), first.current_info()
    assert state.dtype == np.float64 and state.ndim == 1

    obs, info = second.reset(options={"state": state})
    _assert_same(obs, obs_then, "obs at the restore")
    assert obs["rgb_static"].std() > 10  # a real image, not an empty buffer
    _assert_same(info, info_then, "info at the restore")
    _assert_same(second.current_info(), info_then, "current_info at the restore")
    assert np.array_equal(second.get_state(), state)
    if which == "calvin":
        assert obs["scene_obs"][5] == 1 and info["lights"]["led"] == 1

    for k, action in enumerate(actions[30:]):
        step1, step2 = first.step(action), second.step(action)
        _assert_same(step1[0], step2[0], f"obs at step {k}")
        _assert_same(step1[4], step2[4], f"info at step {k}")
        _assert_same(first.current_info(), second.current_info(), f"current_info at step {k}")
    assert np.array_equal(first.get_state(), second.get_state())
    first.close()
    second.close()


def _expert_until_the_button_is_down(env: CalvinEnv) -> tuple[ScriptedAgent, dict[str, np.ndarray]]:
    """Scene D from seed 0 with the scripted expert pressing the button, stopped at the first
    step where the button is past the LED's switching depth (it has just toggled the LED)."""
    env.reset(seed=0)
    agent = ScriptedAgent(seed=0)
    agent.attach(env)
    agent.reset(get_task("turn_on_led").instruction_eval)
    obs = {"robot_obs": env._robot_obs(), "scene_obs": env._scene_obs()}
    for _ in range(100):
        obs, _, _, _, info = env.step(agent.act(obs))
        if info["joints"]["button"] > BUTTON_PRESSED:
            assert info["lights"]["led"] == 1
            return agent, obs
    raise AssertionError("the expert did not press the button in 100 steps")


def test_a_state_with_the_button_held_down_does_not_toggle_the_led_again():
    """The button's edge detector is part of the state: restored with the button held down,
    the next steps must not count a new press (the LED stays as in the original)."""
    first, second = _calvin(), _calvin()
    _, obs = _expert_until_the_button_is_down(first)
    state = first.get_state()
    restored, _ = second.reset(options={"state": state})
    _assert_same(restored, obs)
    # keep pressing for 4 steps (the button stays down), then lift the hand off it
    actions = [np.array([0, 0, -0.5 if k < 4 else 1.0, 0, 0, 0, -1]) for k in range(30)]
    for k, action in enumerate(actions):
        obs, _, _, _, info = first.step(action)
        step2 = second.step(action)
        _assert_same(step2[0], obs, f"obs at step {k}")
        _assert_same(step2[4], info, f"info at step {k}")
        if k < 4:
            assert info["joints"]["button"] > BUTTON_PRESSED
    assert info["lights"]["led"] == 1 and info["joints"]["button"] < BUTTON_PRESSED
    assert np.array_equal(first.get_state(), second.get_state())


def test_the_scripted_expert_acts_the_same_planning_in_a_restored_shadow_env():
    """A policy server runs the privileged expert on a shadow env restored from the real env's
    state before every act (and before reset): its actions must be the real-env expert's, and
    the shadow's info (contacts with the robot included) the real env's, at every step."""
    real, shadow = _calvin(), _calvin()
    real.reset(seed=0)
    on_real = ScriptedAgent(seed=5, variation=True)
    on_shadow = ScriptedAgent(seed=5, variation=True)
    on_real.attach(real)
    on_shadow.attach(shadow)
    obs = {"robot_obs": real._robot_obs(), "scene_obs": real._scene_obs()}
    steps, touched, leds = 0, set(), set()
    for task_name in ("turn_on_led", "rotate_red_block_right"):  # ~20 and ~130 steps
        task = get_task(task_name)
        shadow.reset(options={"state": real.get_state()})
        on_shadow.reset(task.instruction_eval)
        on_real.reset(task.instruction_eval)
        assert on_shadow.task == on_real.task == task_name
        start = real.current_info()
        for _ in range(360):
            shadow.reset(options={"state": real.get_state()})
            _assert_same(shadow.current_info(), real.current_info(), f"{task_name} step {steps}")
            action_shadow = on_shadow.act(obs)
            action_real = on_real.act(obs)
            assert np.array_equal(action_shadow, action_real), (task_name, steps, action_shadow, action_real)
            obs, _, _, _, info = real.step(action_real)
            steps += 1
            touched.update(info["robot_contacts"])
            leds.add(info["lights"]["led"])
            if on_real.done:
                break
        assert on_shadow.done == on_real.done and task.success(start, info), task_name
    assert steps >= 100 and "red_block" in touched and leds == {0, 1}


def test_restoring_into_the_same_env_and_with_a_seed():
    env = _calvin()
    _calvin_start_with_the_led_on(env)
    for action in np.random.default_rng(0).uniform(-1, 1, (5, 7)):
        env.step(action)
    state = env.get_state()
    env.step(np.ones(7))
    obs, _ = env.reset(seed=123, options={"state": state})
    assert np.array_equal(env.get_state(), state)
    assert np.array_equal(obs["scene_obs"], env._scene_obs())


def test_bad_states_are_refused_with_clear_errors():
    env = _calvin()
    env.reset(seed=0)
    state = env.get_state()
    n = state.size
    with pytest.raises(ValueError, match=rf"state must have shape \({n},\)"):
        env.reset(options={"state": state[:-1]})
    with pytest.raises(ValueError, match="shape"):
        env.reset(options={"state": _widowx().get_state()})
    with pytest.raises(ValueError, match="NaN or inf"):
        env.reset(options={"state": np.where(np.arange(n) == 3, np.nan, state)})
    with pytest.raises(ValueError, match="not both"):
        env.reset(options={"state": state, "scene_obs": env._scene_obs()})
    with pytest.raises(ValueError, match="not both"):
        env.reset(options={"state": state, "robot_obs": env._robot_obs()})
    with pytest.raises(ValueError, match="scene A env; this env is scene D"):
        env.reset(options={"state": _calvin(scene="A").get_state()})
    bad = state.copy()
    bad[-1] = 7
    with pytest.raises(ValueError, match="scene code"):
        env.reset(options={"state": bad})
    # the env's own part, from the end: scene, button detector, LED, gripper, joint targets (7)
    for index, value, message in ((-2, 0.5, "button_was_pressed"), (-3, 2.0, "led"),
                                  (-4, 0.3, "gripper_action"), (-5, 9.0, "joint targets")):
        bad = state.copy()
        bad[index] = value
        with pytest.raises(ValueError, match=message):
            env.reset(options={"state": bad})
    # a refused state leaves the env as it was
    assert np.array_equal(env.get_state(), state)

    widowx = _widowx()
    widowx.reset(seed=0)
    with pytest.raises(ValueError, match="state must have shape"):
        widowx.reset(options={"state": state})
    with pytest.raises(ValueError, match="NaN or inf"):
        widowx.reset(options={"state": np.full(widowx.get_state().size, np.inf)})
