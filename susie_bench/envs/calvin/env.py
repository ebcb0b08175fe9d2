"""``CalvinEnv``: one of CALVIN's play tables (A, B, C or D) as a gymnasium environment.

Actions (7-d, 30 Hz control, 8 physics steps of 1/240 s each):

* ``action_mode="relative"`` (default), ``Box(-1, 1, (7,))``: ``(dx, dy, dz, droll, dpitch,
  dyaw, gripper)`` with CALVIN's meaning (calvin_env ``robot/robot.py``). The action is clipped
  to [-1, 1] (here and nowhere else). The env keeps a *commanded* TCP pose, ``target_pos``
  (world xyz) and ``target_euler`` (xyz euler, R = Rz Ry Rx, never wrapped), set from the
  measured TCP at reset; each step ``target_pos += 0.02 * a[0:3]`` and
  ``target_euler += 0.05 * a[3:6]``. So +roll turns the hand about its own x axis, +yaw about
  world z. As in CALVIN the commanded pose is never pulled back toward the measured one nor
  clipped to a workspace; ``target_leash=(metres, radians)`` bounds it instead.
* ``action_mode="absolute"``: target TCP position (3), xyz euler (3), gripper (1).

The gripper opens for ``gripper > 0`` and closes otherwise (closed in ~3 steps, open in ~4, as
CALVIN's). Commanded poses go through calvin_env's IK (see :mod:`controller`) to joint servos
that behave like its PyBullet position control.

Observations (``obs_mode``): ``"rgb"`` (default) gives ``rgb_static`` and ``rgb_gripper``
(uint8) plus ``robot_obs`` (15) and ``scene_obs`` (24); ``"rgbd"`` adds ``depth_static`` and
``depth_gripper`` (float32 metres); ``"state"`` gives only the vectors and renders nothing.
``scene_obs`` always lists the blocks red, blue, pink (CALVIN's order varies by scene).

``info`` (from ``reset`` and ``step``) carries what CALVIN's task tests need, as plain
picklable values:

* ``contacts``: block name -> sorted tuple of what it touches: ``"table"``, ``"slider"``,
  ``"drawer"`` (the table top, the shelf surface behind the sliding door, the drawer bottom),
  ``"robot"``, another block's name, or ``"furniture"`` (any other fixed or moving part).
* ``robot_contacts``: sorted tuple of what the robot touches, with the same names.
* ``joints``: ``{"slider", "drawer", "button", "switch"}`` joint values.
* ``lights``: ``{"lightbulb", "led"}`` as 0/1.
* ``blocks``: block name -> ``{"pos", "quat" (wxyz), "lin_vel", "ang_vel"}`` (world frame).

Reset: ``reset(seed=s)`` samples CALVIN's random start (neutral robot, blocks on the table or
the shelf halves). ``reset(options={"robot_obs": r, "scene_obs": s})`` sets that state; either
option alone sets its part and leaves the other as without options: ``robot_obs`` alone gets a
random scene from the seed (blocks placed clear of the given arm), ``scene_obs`` alone the
neutral robot. Rejected with a ``ValueError`` naming the field and the allowed range:

* ``robot_obs[7:14]`` outside the Panda's joint limits, ``robot_obs[6]`` (gripper width) outside
  [0, 0.08]; ``robot_obs[0:6]`` (TCP position, xyz euler) more than 1 cm / 0.05 rad from the
  joints' forward kinematics (the joints decide the pose; the TCP is only checked);
* ``scene_obs[0:4]`` outside the door's, drawer's, button's or switch's travel;
  ``scene_obs[4]`` (lightbulb) other than "on exactly when the switch is past 0.044";
* a block position ``scene_obs[6+6i:9+6i]`` outside the workspace box (x, y within 0.3 m of
  the desk's edges, z in [0, 1] m);
* a block (with ``scene_obs`` given) that sinks more than 1 cm into another block or the
  furniture (the desk, cabinet, shelf, door, drawer, switch, button, floor), or more than
  1.5 cm into the robot, by MuJoCo's contact depths after placing. Resting and gripped blocks
  are within that: the simulation itself reaches ~8 mm (the fingers' grip, a block pressed
  into the drawer).

Exact state: ``s = env.get_state()`` is the whole state as one float64 vector (MuJoCo's
integration state, then the env's own: commanded pose, joint targets, gripper command, LED and
the button's edge detector, and the scene); ``reset(options={"state": s})``, in this env or a
fresh one of the same scene, restores it exactly: observations, ``info`` and every step on from
it are bit for bit what followed the moment it was taken (``"state"`` goes alone, without
``robot_obs`` or ``scene_obs``; a wrong-sized, non-finite or inconsistent state, or one from
another scene, raises ``ValueError``). A privileged agent can plan in a shadow env restored
from the real one's state before each act.

The env has no task of its own: reward is always 0 and it never terminates (tasks and their
success tests live in :mod:`susie_bench.tasks`). A physics blow-up raises :class:`~susie_bench.envs.physics.PhysicsError`.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces

from susie_bench.envs.calvin import furniture, geometry as L, robot
from susie_bench.envs.calvin.controller import CartesianController
from susie_bench.envs.calvin.transforms import (
    euler_to_mat, euler_to_quat, mat_to_euler, rotation_error, rotvec_to_mat,
)
from susie_bench.envs.calvin.scene import STATIC_CAMERA, SUBSTEPS, CalvinModel, ROBOT_LABEL
from susie_bench.envs.base import MujocoRobotEnv, image_size_hw
from susie_bench.envs.physics import instability_count

POS_STEP = 0.02  # metres per unit of relative action (calvin_env max_rel_pos)
ROT_STEP = 0.05  # radians of euler angle per unit of relative action (calvin_env max_rel_orn)
WORKSPACE_LOW = np.array([-0.55, -0.60, 0.26])
WORKSPACE_HIGH = np.array([0.55, 0.25, 0.85])
BUTTON_PRESSED = 0.01  # the LED toggles when the button passes this depth (rising edge)
SWITCH_ON = 0.044  # the lightbulb is on while the switch is past this
OBS_MODES = ("rgb", "rgbd", "state")
ACTION_MODES = ("relative", "absolute")
RESET_OPTIONS = frozenset({"robot_obs", "scene_obs", "state"})
# get_state(): MuJoCo's integration state (time, qpos, qvel, act, ctrl, warm start, ...), then the
# env's own fields that decide what follows, in this order (see _set_state):
_STATE_SIG = mujoco.mjtState.mjSTATE_INTEGRATION
_ENV_STATE = (("target_pos", 3), ("target_euler", 3), ("q_target", 7), ("gripper_action", 1),
              ("led", 1), ("button_was_pressed", 1), ("scene", 1))
_ENV_STATE_SIZE = sum(n for _, n in _ENV_STATE)
_SCENE_NAMES = tuple(L.SCENES)  # the scene's code in a state is its index here
# Reset validation (see the module docstring, "Reset"): a block's centre must lie within
# BLOCK_REACH of the desk in x and y and inside BLOCK_Z; no block may sink deeper than
# MAX_PENETRATION into another block or the furniture, or MAX_ROBOT_PENETRATION into the robot;
# robot_obs[0:6] must match the joints' TCP within TCP_TOLERANCE. The simulation itself reaches
# ~8 mm: a block pressed into the drawer, the fingers' 100 N grip, and B's and C's evaluation
# start with the long block on the shelf's right half behind the closed door (7 mm into it).
BLOCK_REACH = 0.3
BLOCK_Z = (0.0, 1.0)
MAX_PENETRATION = 0.01
MAX_ROBOT_PENETRATION = 0.015
TCP_TOLERANCE = (0.01, 0.05)  # metres, radians (geodesic angle between the rotations)


class CalvinEnv(MujocoRobotEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}
    _draw_last_group = furniture.FLOOR_GROUP

    def __init__(
        self,
        scene: str = "D",
        obs_mode: str = "rgb",
        action_mode: str = "relative",
        render_mode: str | None = None,
        static_size: int | tuple[int, int] = 200,
        gripper_size: int | tuple[int, int] = 84,
        render_size: int | tuple[int, int] = 400,
        target_leash: tuple[float, float] | None = None,
    ):
        if scene not in L.SCENES:
            raise ValueError(f"unknown scene {scene!r}; expected one of {sorted(L.SCENES)}")
        if obs_mode not in OBS_MODES:
            raise ValueError(f"unknown obs_mode {obs_mode!r}; expected one of {OBS_MODES}")
        if action_mode not in ACTION_MODES:
            raise ValueError(f"unknown action_mode {action_mode!r}; expected one of {ACTION_MODES}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"unknown render_mode {render_mode!r}; expected None or 'rgb_array'")
        if target_leash is not None:
            target_leash = tuple(float(v) for v in target_leash)
            if len(target_leash) != 2 or min(target_leash) <= 0:
                raise ValueError(f"target_leash must be None or (metres, radians) > 0, got {target_leash!r}")
        self.target_leash = target_leash
        self.layout = L.SCENES[scene]
        self.obs_mode = obs_mode
        self.action_mode = action_mode
        self.render_mode = render_mode
        self._cm = CalvinModel.build(self.layout)
        self.model = self._cm.model
        self.data = mujoco.MjData(self.model)
        self._controller = CartesianController(self._cm)

        static_hw, gripper_hw, render_hw = (image_size_hw(s) for s in (static_size, gripper_size, render_size))
        obs_spaces: dict[str, spaces.Space] = {
            "robot_obs": spaces.Box(-np.inf, np.inf, (15,), np.float64),
            "scene_obs": spaces.Box(-np.inf, np.inf, (24,), np.float64),
        }
        views = {}
        if obs_mode != "state":
            views["static"] = (STATIC_CAMERA, *static_hw)
            views["gripper"] = (robot.GRIPPER_CAMERA, *gripper_hw)
            obs_spaces["rgb_static"] = spaces.Box(0, 255, (*static_hw, 3), np.uint8)
            obs_spaces["rgb_gripper"] = spaces.Box(0, 255, (*gripper_hw, 3), np.uint8)
            if obs_mode == "rgbd":
                obs_spaces["depth_static"] = spaces.Box(0, np.inf, static_hw, np.float32)
                obs_spaces["depth_gripper"] = spaces.Box(0, np.inf, gripper_hw, np.float32)
        if render_mode == "rgb_array":
            views["render"] = (STATIC_CAMERA, *render_hw)
        self.observation_space = spaces.Dict(obs_spaces)
        if action_mode == "relative":
            self.action_space = spaces.Box(-1.0, 1.0, (7,), np.float32)
        else:
            low = np.concatenate([WORKSPACE_LOW, [-np.pi] * 3, [-1.0]])
            high = np.concatenate([WORKSPACE_HIGH, [np.pi] * 3, [1.0]])
            self.action_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self._views = views
        self._renderer = None  # created on first use, see _render

        # The commanded TCP pose, as calvin_env's Robot.target_pos / target_orn: world xyz and
        # xyz euler angles (R = Rz Ry Rx), never wrapped.
        self._target_pos = np.zeros(3)
        self._target_euler = np.zeros(3)
        self._q_target = robot.NEUTRAL_JOINTS.copy()
        self._gripper_action = 1.0
        self._led = 0
        self._button_was_pressed = False
        self._bad_physics_count = 0
        self._state_size = mujoco.mj_stateSize(self.model, _STATE_SIG) + _ENV_STATE_SIZE
        self._sv = _StepViews(self._cm, self.model, self.data)

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - RESET_OPTIONS
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; expected {sorted(RESET_OPTIONS)}")
        if "state" in options:
            if len(options) > 1:
                raise ValueError("give either 'robot_obs' / 'scene_obs' (a state to set up) or 'state' (an "
                                 "exact state from get_state()), not both")
            self._set_state(options["state"])
            return self._observation(), self._info()
        mujoco.mj_resetData(self.model, self.data)
        self._bad_physics_count = 0
        if "robot_obs" in options:
            self._set_robot(_vector(options["robot_obs"], 15, "robot_obs"), check_tcp=True)
        else:
            self._set_robot_neutral()
        if "scene_obs" in options:
            self._set_scene(_vector(options["scene_obs"], 24, "scene_obs"))
        else:
            self._sample_scene()
        mujoco.mj_forward(self.model, self.data)
        if "scene_obs" in options:
            self._check_penetration()
        self._update_lights()
        return self._observation(), self._info()

    def step(self, action):
        action = self._check_action(action)
        if self.action_mode == "relative":
            action = np.minimum(np.maximum(action, -1.0), 1.0)  # np.clip, without its overhead
            # CALVIN's rule: the numbers are added to the commanded euler angles (not rotations
            # about world axes), so +roll turns the TCP about its own x axis, +yaw about world z.
            pos = self._target_pos + POS_STEP * action[:3]
            euler = self._target_euler + ROT_STEP * action[3:6]
        else:
            pos, euler = action[:3].copy(), action[3:6].copy()
        if self.target_leash is not None:
            pos, euler = self._leash_target(pos, euler)
        self._target_pos, self._target_euler = pos, euler
        self._gripper_action = 1.0 if action[6] > 0 else -1.0

        sv = self._sv
        q = sv.arm_qpos.copy()
        self._q_target = self._controller.solve(q, pos, euler_to_mat(euler))
        sv.arm_ctrl[:] = _servo_setpoint(q, self._q_target)
        sv.finger_ctrl[:] = robot.FINGER_TRAVEL if self._gripper_action > 0 else 0.0
        mujoco.mj_step(self.model, self.data, nstep=SUBSTEPS)
        self._check_physics()
        self._recompute_positions()
        self._update_lights()
        return self._observation(), 0.0, False, False, self._info()

    # -- exact state -----------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """The full state as one float64 vector: MuJoCo's integration state (``mj_getState``
        with ``mjSTATE_INTEGRATION``: time, positions, velocities, actuator activations and
        controls, the constraint solver's warm start, ...), then the commanded TCP position (3)
        and xyz euler angles (3), the joint targets (7), the gripper command (+-1), the LED
        (0/1), the button's edge detector (0/1) and the scene (0-3 for A-D).
        ``reset(options={"state": ...})`` restores it exactly."""
        physics = np.empty(self._state_size - _ENV_STATE_SIZE)
        mujoco.mj_getState(self.model, self.data, physics, _STATE_SIG)
        return np.concatenate([
            physics, self._target_pos, self._target_euler, self._q_target,
            [self._gripper_action, self._led, float(self._button_was_pressed), _scene_code(self.layout.name)],
        ])

    def _set_state(self, state) -> None:
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self._state_size,):
            raise ValueError(f"state must have shape ({self._state_size},) (from CalvinEnv.get_state()), "
                             f"got {state.shape}")
        if not np.all(np.isfinite(state)):
            raise ValueError("state contains NaN or inf")
        parts, start = {}, self._state_size - _ENV_STATE_SIZE
        for name, n in _ENV_STATE:
            parts[name] = state[start:start + n].copy()
            start += n
        scene = self.layout.name
        if parts["scene"][0] != _scene_code(scene):
            code = float(parts["scene"][0])
            if code.is_integer() and 0 <= code < len(_SCENE_NAMES):
                raise ValueError(f"state is from a scene {_SCENE_NAMES[int(code)]} env; "
                                 f"this env is scene {scene}")
            raise ValueError(f"state's scene code {code} is not one of 0-{len(_SCENE_NAMES) - 1} "
                             f"(scenes {', '.join(_SCENE_NAMES)})")
        q_target = parts["q_target"]
        if np.any(q_target < robot.JOINT_LOWER - 1e-6) or np.any(q_target > robot.JOINT_UPPER + 1e-6):
            raise ValueError(f"state's joint targets {q_target} are outside the Panda's limits "
                             f"[{robot.JOINT_LOWER}, {robot.JOINT_UPPER}]")
        for name, allowed in (("gripper_action", (-1.0, 1.0)), ("led", (0.0, 1.0)),
                              ("button_was_pressed", (0.0, 1.0))):
            if parts[name][0] not in allowed:
                raise ValueError(f"state's {name} is {parts[name][0]}; expected one of {allowed}")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        mujoco.mj_setState(m, d, state[:self._state_size - _ENV_STATE_SIZE], _STATE_SIG)
        self._target_pos, self._target_euler = parts["target_pos"], parts["target_euler"]
        self._q_target = q_target
        self._gripper_action = float(parts["gripper_action"][0])
        self._led = int(parts["led"][0])
        self._button_was_pressed = bool(parts["button_was_pressed"][0])
        self._bad_physics_count = instability_count(d)
        self._recompute_positions()
        # The edge detector is restored as it was, so only paint the lights: re-running it here
        # could toggle the LED of a state whose detector disagrees with the button's depth.
        self._paint_lights()

    # -- state -----------------------------------------------------------------------------
    def _set_robot_neutral(self) -> None:
        robot_obs = np.zeros(15)
        robot_obs[6] = 2 * robot.FINGER_TRAVEL
        robot_obs[7:14] = robot.NEUTRAL_JOINTS
        robot_obs[14] = 1.0
        self._set_robot(robot_obs, check_tcp=False)

    def _set_robot(self, robot_obs: np.ndarray, check_tcp: bool) -> None:
        joints, width = robot_obs[7:14], robot_obs[6]
        if np.any(joints < robot.JOINT_LOWER - 1e-6) or np.any(joints > robot.JOINT_UPPER + 1e-6):
            raise ValueError(
                f"robot_obs[7:14] joint angles {joints} outside the Panda's limits "
                f"[{robot.JOINT_LOWER}, {robot.JOINT_UPPER}]"
            )
        if not -1e-6 <= width <= 2 * robot.FINGER_TRAVEL + 1e-6:
            raise ValueError(f"robot_obs[6] gripper width {width} outside [0, {2 * robot.FINGER_TRAVEL}]")
        tcp_pos, tcp_mat = self._controller.forward(joints)
        if check_tcp:
            # The joints are authoritative; the TCP pose beside them must be theirs.
            pos_err = float(np.linalg.norm(robot_obs[0:3] - tcp_pos))
            rot_err = float(np.linalg.norm(rotation_error(euler_to_mat(robot_obs[3:6]), tcp_mat)))
            max_pos, max_rot = TCP_TOLERANCE
            if pos_err > max_pos:
                raise ValueError(
                    f"robot_obs[0:3] TCP position {robot_obs[0:3]} is {pos_err:.4f} m from the joints' "
                    f"forward kinematics {np.round(tcp_pos, 4)}; allowed {max_pos} m (robot_obs[7:14] decide)"
                )
            if rot_err > max_rot:
                raise ValueError(
                    f"robot_obs[3:6] TCP orientation {robot_obs[3:6]} is {rot_err:.4f} rad from the joints' "
                    f"forward kinematics {np.round(mat_to_euler(tcp_mat), 4)}; allowed {max_rot} rad "
                    "(robot_obs[7:14] decide)"
                )
        d, cm = self.data, self._cm
        d.qpos[cm.arm_qpos] = joints
        d.qpos[cm.finger_qpos] = np.clip(width, 0, 2 * robot.FINGER_TRAVEL) / 2
        self._gripper_action = 1.0 if robot_obs[14] > 0 else -1.0
        self._q_target = joints.copy()
        d.ctrl[cm.arm_actuators] = joints
        d.act[self.model.actuator_actadr[cm.arm_actuators]] = joints  # the filtered set points
        d.ctrl[cm.finger_actuators] = robot.FINGER_TRAVEL if self._gripper_action > 0 else 0.0
        self._target_pos, self._target_euler = tcp_pos, mat_to_euler(tcp_mat)

    def _set_scene(self, scene_obs: np.ndarray) -> None:
        d, cm = self.data, self._cm
        ranges = {"slider": self.layout.slider_travel, "drawer": L.DRAWER_TRAVEL,
                  "button": L.BUTTON_TRAVEL, "switch": L.SWITCH_TRAVEL}
        for i, key in enumerate(("slider", "drawer", "button", "switch")):
            value = scene_obs[i]
            if not -1e-3 <= value <= ranges[key] + 1e-3:
                raise ValueError(f"scene_obs[{i}] ({key}) = {value} outside [0, {ranges[key]}]")
            d.qpos[cm.furniture_qpos[key]] = np.clip(value, 0, ranges[key])
        bulb_from_switch = int(scene_obs[3] > SWITCH_ON)
        if int(round(scene_obs[4])) != bulb_from_switch:
            raise ValueError(
                f"scene_obs[4] (lightbulb {scene_obs[4]}) contradicts the switch at {scene_obs[3]}: "
                f"the bulb is on exactly when the switch is past {SWITCH_ON}"
            )
        self._led = int(round(scene_obs[5]))
        low, high = self._block_box()
        for i, block in enumerate(L.BLOCK_NAMES):
            pose = scene_obs[6 + 6 * i: 12 + 6 * i]
            if np.any(pose[:3] < low) or np.any(pose[:3] > high):
                raise ValueError(
                    f"scene_obs[{6 + 6 * i}:{9 + 6 * i}] ({block} position) = {pose[:3]} outside the "
                    f"workspace box x in [{low[0]:.2f}, {high[0]:.2f}], y in [{low[1]:.2f}, {high[1]:.2f}], "
                    f"z in [{low[2]:.2f}, {high[2]:.2f}]"
                )
            adr = cm.block_qpos[block]
            d.qpos[adr:adr + 3] = pose[:3]
            d.qpos[adr + 3:adr + 7] = euler_to_quat(pose[3:])
        # The LED state is authoritative; the edge detector starts from the button's actual
        # depth so a reset never counts as a press (one press always toggles).
        self._button_was_pressed = bool(d.qpos[cm.furniture_qpos["button"]] > BUTTON_PRESSED)

    @staticmethod
    def _block_box() -> tuple[np.ndarray, np.ndarray]:
        """Where a block's centre may be set: the desk's x, y extent +- BLOCK_REACH, z in BLOCK_Z."""
        low = np.array([L.DESK_X[0] - BLOCK_REACH, L.DESK_Y[0] - BLOCK_REACH, BLOCK_Z[0]])
        high = np.array([L.DESK_X[1] + BLOCK_REACH, L.DESK_Y[1] + BLOCK_REACH, BLOCK_Z[1]])
        return low, high

    def _check_penetration(self) -> None:
        """After mj_forward: no block may sink deeper than MAX_PENETRATION into another block or
        the furniture, or than MAX_ROBOT_PENETRATION into the robot (MuJoCo's contact depths)."""
        label, d = self._cm.geom_label, self.data
        for (g1, g2), dist in zip(d.contact.geom[: d.ncon].tolist(), d.contact.dist[: d.ncon].tolist()):
            if dist >= -MAX_PENETRATION:
                continue
            a, b = label[g1], label[g2]
            if a not in L.BLOCK_NAMES:
                a, b = b, a
            if a not in L.BLOCK_NAMES:
                continue
            allowed = MAX_ROBOT_PENETRATION if b == ROBOT_LABEL else MAX_PENETRATION
            if -dist <= allowed:
                continue
            i = L.BLOCK_NAMES.index(a)
            what = {ROBOT_LABEL: "the robot (robot_obs)", "table": "the desk or cabinet (table)",
                    "slider": "the shelf (slider)", "drawer": "the drawer",
                    "furniture": "the furniture (door, switch, button or floor)"}.get(b, b)
            raise ValueError(
                f"scene_obs[{6 + 6 * i}:{9 + 6 * i}] ({a} position) puts it {-dist * 1e3:.1f} mm deep "
                f"into {what}; at most {allowed * 1e3:.0f} mm is allowed"
            )

    def _sample_scene(self) -> None:
        """CALVIN's random start: each block on a uniformly chosen surface (table, slider left,
        slider right) at a uniform point of that surface's spawn box, yaw uniform in [-pi, pi],
        resampled until no block touches anything but the surface it stands on."""
        lay, rng, d, cm = self.layout, self.np_random, self.data, self._cm
        boxes = {
            "table": (lay.table_spawn_x, L.TABLE_SPAWN_Y, L.BLOCK_REST_Z),
            "slider_left": (lay.slider_left_spawn_x, L.SLIDER_SPAWN_Y, L.SLIDER_REST_Z),
            "slider_right": (lay.slider_right_spawn_x, L.SLIDER_SPAWN_Y, L.SLIDER_REST_Z),
        }
        support = {"table": "table", "slider_left": "slider", "slider_right": "slider"}
        self._led = 0
        self._button_was_pressed = False
        for _ in range(1000):
            chosen = {}
            for block in L.BLOCK_NAMES:
                surface = list(boxes)[rng.integers(3)]
                (x0, x1), (y0, y1), z = boxes[surface]
                adr = cm.block_qpos[block]
                d.qpos[adr:adr + 3] = [rng.uniform(x0, x1), rng.uniform(y0, y1), z]
                d.qpos[adr + 3:adr + 7] = euler_to_quat(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))
                chosen[block] = support[surface]
            mujoco.mj_forward(self.model, d)
            contacts = self._contacts()
            if all(contacts[b] == (chosen[b],) for b in L.BLOCK_NAMES):
                return
        raise RuntimeError("could not sample a collision-free block placement in 1000 tries")

    # -- per step --------------------------------------------------------------------------
    def _leash_target(self, pos: np.ndarray, euler: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The optional ``target_leash`` (not CALVIN's behaviour): keep the commanded pose inside
        the workspace box and within (metres, radians) of the measured TCP, so pushing against
        an obstacle cannot wind it up."""
        max_lead, max_angle = self.target_leash
        tcp = self.data.site_xpos[self._cm.tcp_site]
        lead = pos - tcp
        dist = np.linalg.norm(lead)
        if dist > max_lead:
            pos = tcp + lead * (max_lead / dist)
        pos = np.clip(pos, WORKSPACE_LOW, WORKSPACE_HIGH)
        tcp_mat = self.data.site_xmat[self._cm.tcp_site].reshape(3, 3)
        rot_lead = rotation_error(euler_to_mat(euler), tcp_mat)
        angle = np.linalg.norm(rot_lead)
        if angle > max_angle:
            pulled = mat_to_euler(rotvec_to_mat(rot_lead * (max_angle / angle)) @ tcp_mat)
            # keep the angles continuous with the unwrapped commanded ones
            euler = pulled + 2 * np.pi * np.round((euler - pulled) / (2 * np.pi))
        return pos, euler

    def _update_lights(self) -> None:
        pressed = bool(self._sv.qpos[self._cm.furniture_qpos["button"]] > BUTTON_PRESSED)
        if pressed and not self._button_was_pressed:
            self._led = 1 - self._led
        self._button_was_pressed = pressed
        self._paint_lights()

    def _paint_lights(self) -> None:
        """The LED's and the lightbulb's colours from their current states."""
        rgba, cm = self._sv.geom_rgba, self._cm
        rgba[cm.led_geom] = furniture.LED_ON if self._led else furniture.LIGHT_OFF
        rgba[cm.lightbulb_geom] = furniture.LIGHTBULB_ON if self._lightbulb() else furniture.LIGHT_OFF

    def _recompute_positions(self) -> None:
        """Positions, contacts and camera poses of the current state. mj_step leaves them as
        they were before its last integration (and mj_setState does not compute them); redoing
        them here makes observations, info and a reset to this state agree exactly. (They do not
        feed the dynamics: the next mj_step recomputes everything from the state.)"""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)  # the gripper camera rides on the hand
        mujoco.mj_collision(m, d)

    def _lightbulb(self) -> int:
        return int(self._sv.qpos[self._cm.furniture_qpos["switch"]] > SWITCH_ON)

    # -- observation and info --------------------------------------------------------------
    def _robot_obs(self) -> np.ndarray:
        sv = self._sv
        obs = np.empty(15)
        obs[0:3] = sv.tcp_xpos
        obs[3:6] = mat_to_euler(sv.tcp_xmat)
        fingers = sv.finger_qpos.tolist()
        obs[6] = fingers[0] + fingers[1]  # what numpy's sum of the two gives
        obs[7:14] = sv.arm_qpos
        obs[14] = self._gripper_action
        return obs

    def _scene_obs(self) -> np.ndarray:
        sv = self._sv
        obs = np.empty(24)
        qpos = sv.qpos
        obs[0:4] = [qpos[adr] for adr in sv.furniture_adr]
        obs[4] = self._lightbulb()
        obs[5] = self._led
        for i, (xpos, xmat) in enumerate(sv.block_pose):
            obs[6 + 6 * i:9 + 6 * i] = xpos
            obs[9 + 6 * i:12 + 6 * i] = mat_to_euler(xmat)
        return obs

    def _observation(self) -> dict[str, np.ndarray]:
        obs = {"robot_obs": self._robot_obs(), "scene_obs": self._scene_obs()}
        if self.obs_mode != "state":
            images = self._render(("static", "gripper"))
            for view in ("static", "gripper"):
                rgb, depth = images[view]
                obs[f"rgb_{view}"] = rgb
                if self.obs_mode == "rgbd":
                    obs[f"depth_{view}"] = depth
        return obs

    def _contacts(self) -> dict[str, tuple[str, ...]]:
        """What each block and the robot touch: {block or "robot": sorted labels}."""
        label = self._cm.geom_label
        touching: dict[str, set[str]] = {b: set() for b in _TOUCHERS}
        # A plain loop: a step has a few dozen contacts, fewer than numpy's per-call overhead.
        d = self.data
        for g1, g2 in d.contact.geom[: d.ncon].tolist():
            a, b = label[g1], label[g2]
            if a in touching:
                touching[a].add(b)
            if b in touching:
                touching[b].add(a)
        return {name: tuple(sorted(s)) for name, s in touching.items()}

    def current_info(self) -> dict[str, Any]:
        """The ``info`` of the current state, as ``reset`` and ``step`` return it (for privileged
        agents and tools that need it between steps)."""
        return self._info()

    def _info(self) -> dict[str, Any]:
        sv = self._sv
        contacts = self._contacts()
        robot_contacts = contacts.pop(ROBOT_LABEL)
        blocks = {}
        for block, (xpos, xquat, lin_vel, xmat, ang_vel) in zip(L.BLOCK_NAMES, sv.block_state):
            blocks[block] = {
                "pos": xpos.copy(),
                "quat": xquat.copy(),
                "lin_vel": lin_vel.copy(),
                # free-joint angular velocity is in the body frame; report it in the world frame
                "ang_vel": xmat @ ang_vel,
            }
        qpos = sv.qpos
        joints = [float(qpos[adr]) for adr in sv.furniture_adr]
        return {
            "contacts": contacts,
            "robot_contacts": robot_contacts,
            "joints": dict(zip(_FURNITURE_KEYS, joints)),
            "lights": {"lightbulb": int(joints[3] > SWITCH_ON), "led": self._led},
            "blocks": blocks,
        }


class _StepViews:
    """Views into the model's and data's arrays that a step reads and writes, made once (each
    attribute access of an MjData array builds a new numpy array), with contiguous index
    ranges as slices."""

    def __init__(self, cm: CalvinModel, model: mujoco.MjModel, data: mujoco.MjData):
        self.qpos, self.qvel, self.ctrl = data.qpos, data.qvel, data.ctrl
        self.geom_rgba = model.geom_rgba
        self.arm_qpos = self.qpos[_as_index(cm.arm_qpos)]
        self.finger_qpos = self.qpos[_as_index(cm.finger_qpos)]
        self.arm_ctrl = self.ctrl[_as_index(cm.arm_actuators)]
        self.finger_ctrl = self.ctrl[_as_index(cm.finger_actuators)]
        for name, view in (("arm_qpos", self.arm_qpos), ("finger_qpos", self.finger_qpos),
                           ("arm_ctrl", self.arm_ctrl), ("finger_ctrl", self.finger_ctrl)):
            if not np.shares_memory(view, data.qpos if "qpos" in name else data.ctrl):
                raise AssertionError(f"{name}: the model's addresses are not contiguous")
        self.tcp_xpos = data.site_xpos[cm.tcp_site]
        self.tcp_xmat = data.site_xmat[cm.tcp_site]
        self.furniture_adr = tuple(int(cm.furniture_qpos[key]) for key in _FURNITURE_KEYS)
        self.block_pose = [(data.xpos[cm.block_body[b]], data.xmat[cm.block_body[b]]) for b in L.BLOCK_NAMES]
        self.block_state = []
        for b in L.BLOCK_NAMES:
            body, dof = cm.block_body[b], cm.block_dof[b]
            self.block_state.append((data.xpos[body], data.xquat[body], self.qvel[dof:dof + 3],
                                     data.xmat[body].reshape(3, 3), self.qvel[dof + 3:dof + 6]))


def _as_index(adr: np.ndarray):
    """A slice for a run of consecutive addresses (its view writes through), else the array."""
    adr = np.asarray(adr)
    if adr.size and np.array_equal(adr, np.arange(adr[0], adr[0] + adr.size)):
        return slice(int(adr[0]), int(adr[0]) + adr.size)
    return adr


def _servo_setpoint(q: np.ndarray, q_target: np.ndarray) -> np.ndarray:
    """The arm servos' set point that makes each joint cover, in one control step, what
    PyBullet's POSITION_CONTROL (calvin_env: max velocity 2 rad/s) covers: per physics step the
    joint moves 0.1 of its remaining error, at most 2 rad/s. The servos alone do the first part
    (a first-order lag, see robot.add_panda); a joint the velocity limit holds back gets a
    nearer set point that ends the step where PyBullet's would."""
    err = q_target - q
    if max(map(abs, err.tolist())) <= _SERVO_FREE:
        return q_target
    left = err.copy()
    for _ in range(SUBSTEPS):
        left -= np.minimum(np.maximum(robot.PYBULLET_GAIN * left, -_SERVO_MAX_STEP), _SERVO_MAX_STEP)
    return q + (err - left) / _SERVO_LAG


_SERVO_MAX_STEP = robot.ARM_MAX_VELOCITY * robot.PYBULLET_STEP  # rad per physics step
_SERVO_FREE = _SERVO_MAX_STEP / robot.PYBULLET_GAIN  # errors up to this are not velocity limited
_SERVO_LAG = 1 - (1 - robot.PYBULLET_GAIN) ** SUBSTEPS  # share of the error the servos cover per step
_FURNITURE_KEYS = ("slider", "drawer", "button", "switch")
_TOUCHERS = (*L.BLOCK_NAMES, ROBOT_LABEL)


def _scene_code(scene: str) -> float:
    return float(_SCENE_NAMES.index(scene))


def _vector(value, n: int, name: str) -> np.ndarray:
    vec = np.asarray(value, dtype=np.float64)
    if vec.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {vec.shape}")
    if not np.all(np.isfinite(vec)):
        raise ValueError(f"{name} contains NaN or inf")
    return vec
