"""``WidowXEnv``: one of the SuSIE paper's real-world WidowX scenes (A, B or C), or one of the
bridge-like training scenes (``"bridge-<k>"``, :mod:`susie_bench.envs.widowx.training_scenes`), as a
gymnasium environment.

Actions, BridgeData's convention (7-d, 5 Hz control, physics at ``scene.PHYSICS_TIMESTEP``):

* ``action[0:3]``: end-effector position change, metres, world (= robot base) axes;
* ``action[3:6]``: end-effector rotation change (roll, pitch, yaw) in radians: the rotation
  ``Rz(yaw) Ry(pitch) Rx(roll)`` applied about the world axes through the end effector;
* ``action[6]``: absolute gripper command in [0, 1], 1 open, 0 closed (linear in between).

The action is clipped to :data:`ACTION_LOW` / :data:`ACTION_HIGH` (+-5 cm and +-0.25 rad per
step; BridgeData's own steps are at most about 2-3 cm), here and nowhere else. The env keeps a
*commanded* end-effector pose, set from the measured one at reset; each step adds the action to
it (SimplerEnv's target-delta control), keeps it inside the scene's workspace box and at most
:data:`LEASH` (5 cm, 0.5 rad) ahead of the measured pose, so that pushing against the table
does not wind it up. Damped least-squares IK (:mod:`controller`) turns it into joint set
points for the servos.

Observations (``obs_mode``): ``"rgb"`` (default) gives ``rgb_static`` (the BridgeData camera,
``image_size``, default 256 x 256, uint8) plus ``robot_obs`` and ``scene_obs``; ``"rgbd"``
adds ``depth_static`` (float32 metres); ``"state"`` gives only the vectors and renders nothing.

* ``robot_obs`` (14): end-effector position (0-2), its xyz euler angles (3-5, R = Rz Ry Rx),
  gripper opening in [0, 1] (6), the six arm joints (7-12), the last gripper command (13).
* ``scene_obs`` (7 per object, in ``scene.objects`` order): position and wxyz quaternion.

``info`` (from ``reset`` and ``step``, plain picklable values), what success tests and a
privileged expert need:

* ``objects``: name -> ``{"pos", "quat" (wxyz), "lin_vel", "ang_vel"}`` (world frame);
* ``contacts``: name -> sorted tuple of what the object touches: another object's name,
  ``"robot"``, or scenery (``"table"``, ``"counter"``, ``"sink"``, ``"rack"``, ``"faucet"``,
  ``"stove"``);
* ``grasped``: name -> whether both finger pads touch it;
* ``robot_contacts``: what the robot touches;
* ``robot``: ``{"ee_pos", "ee_quat", "pinch_pos" (between the pads), "gripper_gap" (m between
  the pads), "joints", "gripper_command", "target_pos", "target_quat"}``.

Reset: ``reset(seed=s)`` puts the objects at a random start (each uniform in its spawn region,
apart from the others; a training scene draws it with its own sampler; a draw that sinks one
object into another is redrawn) and lets them settle. ``reset(options={"layout": {name: (x,
y, z, yaw)}})`` puts every object at the given placement (all of the scene's objects, nothing else;
positions inside the scene's box) and lets them settle for :data:`SETTLE_TIME`; a placement
that sinks an object more than :data:`MAX_PENETRATION` into anything raises
:class:`OverlapError` (a ``ValueError``).
``reset(options={"state": s})`` restores ``s = env.get_state()`` exactly (physics and the
commanded pose): stepping on from it repeats what followed the moment it was taken. The robot
starts at SimplerEnv's home pose, gripper open, except under ``"state"``. Wrong-shaped or
non-finite actions, unknown options and bad states raise ``ValueError``; a physics blow-up
raises :class:`~susie_bench.envs.physics.PhysicsError`. Reward is always 0 and the env never
terminates: tasks live in :mod:`susie_bench.tasks.widowx`.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces

from susie_bench.envs.calvin.transforms import euler_to_mat, mat_to_euler, rotation_error, rotvec_to_mat
from susie_bench.envs.base import MujocoRobotEnv, image_size_hw
from susie_bench.envs.physics import instability_count
from susie_bench.envs.widowx import placement, robot
from susie_bench.envs.widowx.controller import CartesianController
from susie_bench.envs.widowx.scene import CAMERA, ROBOT_LABEL, SCENES, SUBSTEPS, SceneLayout, WidowXModel
from susie_bench.envs.widowx.training_scenes import training_scene

ACTION_LOW = np.array([-0.05, -0.05, -0.05, -0.25, -0.25, -0.25, 0.0], dtype=np.float32)
ACTION_HIGH = np.array([0.05, 0.05, 0.05, 0.25, 0.25, 0.25, 1.0], dtype=np.float32)
LEASH = (0.05, 0.5)  # metres, radians the commanded pose may lead the measured one
SETTLE_TIME = 0.4  # s of physics after placing a layout, the robot holding still
MAX_PENETRATION = 0.004  # m an object may sink into anything when a layout is placed


_ACTION_LOW, _ACTION_HIGH = ACTION_LOW.astype(np.float64), ACTION_HIGH.astype(np.float64)


def get_scene(scene: str | SceneLayout) -> SceneLayout:
    """A scene by name: ``"A"``, ``"B"``, ``"C"`` (the paper's) or ``"bridge-<k>"`` (the
    bridge-like training scenes, :mod:`susie_bench.envs.widowx.training_scenes`); a
    :class:`SceneLayout` is returned as it is."""
    if isinstance(scene, SceneLayout):
        return scene
    if isinstance(scene, str) and scene in SCENES:
        return SCENES[scene]
    if isinstance(scene, str) and scene.startswith("bridge-"):
        try:
            index = int(scene.removeprefix("bridge-"))
        except ValueError:
            index = -1
        if index >= 0:
            return training_scene(index)
    raise ValueError(f"unknown WidowX scene {scene!r}; expected one of {sorted(SCENES)} or 'bridge-<k>' "
                     "(a bridge-like training scene)")


class OverlapError(ValueError):
    """A layout puts an object deeper than MAX_PENETRATION into something."""


OBS_MODES = ("rgb", "rgbd", "state")
RESET_OPTIONS = frozenset({"layout", "state"})
ROBOT_OBS_SIZE = 14
OBJECT_OBS_SIZE = 7
_STATE_SIG = mujoco.mjtState.mjSTATE_INTEGRATION
# commanded position, commanded rotation matrix (row-major; a quaternion's round trip would change
# its last bits, and the simulation amplifies those), gripper command
_CONTROLLER_STATE = 3 + 9 + 1


class WidowXEnv(MujocoRobotEnv):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        scene: str | SceneLayout = "A",
        obs_mode: str = "rgb",
        render_mode: str | None = None,
        image_size: int | tuple[int, int] = 256,
        render_size: int | tuple[int, int] = (480, 640),
    ):
        if obs_mode not in OBS_MODES:
            raise ValueError(f"unknown obs_mode {obs_mode!r}; expected one of {OBS_MODES}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"unknown render_mode {render_mode!r}; expected None or 'rgb_array'")
        self.scene = get_scene(scene)
        self.obs_mode = obs_mode
        self.render_mode = render_mode
        self._wm = WidowXModel.build(self.scene)
        self.model = self._wm.model
        self.data = mujoco.MjData(self.model)
        self._controller = CartesianController(self.model)

        image_hw, render_hw = image_size_hw(image_size), image_size_hw(render_size)
        n_objects = len(self.scene.objects)
        obs_spaces: dict[str, spaces.Space] = {
            "robot_obs": spaces.Box(-np.inf, np.inf, (ROBOT_OBS_SIZE,), np.float64),
            "scene_obs": spaces.Box(-np.inf, np.inf, (OBJECT_OBS_SIZE * n_objects,), np.float64),
        }
        views = {}
        if obs_mode != "state":
            views["static"] = (CAMERA, *image_hw)
            obs_spaces["rgb_static"] = spaces.Box(0, 255, (*image_hw, 3), np.uint8)
            if obs_mode == "rgbd":
                obs_spaces["depth_static"] = spaces.Box(0, np.inf, image_hw, np.float32)
        if render_mode == "rgb_array":
            views["render"] = (CAMERA, *render_hw)
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        self._views = views
        self._renderer = None  # made on first use, see _render
        self._workspace = (np.array(self.scene.workspace_low), np.array(self.scene.workspace_high))
        self._target_pos = np.zeros(3)
        self._target_mat = np.eye(3)
        self._gripper_command = 1.0
        self._bad_physics_count = 0
        self._state_size = mujoco.mj_stateSize(self.model, _STATE_SIG) + _CONTROLLER_STATE

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - RESET_OPTIONS
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; expected {sorted(RESET_OPTIONS)}")
        if len(options) > 1:
            raise ValueError("give either 'layout' (object placements, then settling) or 'state' (an exact "
                             "state from get_state()), not both")
        if "state" in options:
            self._set_state(options["state"])
        elif "layout" in options:
            self._place(placement.check_layout(self.scene, options["layout"]))
        else:
            self._place_random()
        return self._observation(), self._info()

    def _place_random(self, attempts: int = 20) -> None:
        """A random start. The samplers keep footprints (bounding boxes) apart, and a part that
        overhangs its box (a pot's handle) now and then sinks into a neighbour: such a draw is
        redrawn (about 1 in 400 starts of scene B)."""
        sample = self.scene.sample or placement.sample_layout
        for _ in range(attempts):
            try:
                return self._place(sample(self.scene, self.np_random))
            except OverlapError:
                continue
        raise RuntimeError(f"scene {self.scene.name}: {attempts} random starts in a row had overlapping objects")

    def step(self, action):
        action = np.minimum(np.maximum(self._check_action(action), _ACTION_LOW), _ACTION_HIGH)  # np.clip
        pos = self._target_pos + action[:3]
        mat = euler_to_mat(action[3:6]) @ self._target_mat
        self._target_pos, self._target_mat = self._leash(pos, mat)
        self._gripper_command = float(action[6])
        d, wm = self.data, self._wm
        # IK starts from the last set point: it is where the arm was sent, next to the answer
        # (two or three iterations instead of ten from the measured joints), and part of the
        # exact state (ctrl), so a restored state steps on identically.
        d.ctrl[wm.arm_actuators] = self._controller.solve(d.ctrl[wm.arm_actuators], self._target_pos,
                                                          self._target_mat)
        d.ctrl[wm.gripper_actuator] = robot.finger_target(self._gripper_command)
        mujoco.mj_step(self.model, d, nstep=SUBSTEPS)
        self._check_physics()
        # mj_step leaves positions and contacts as they were before its last integration;
        # recompute them so observations, info and get_state() all describe the same moment.
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)
        return self._observation(), 0.0, False, False, self._info()

    # -- exact state -----------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """The full state (MuJoCo's integration state, then the commanded pose and gripper
        command) as one float64 vector; ``reset(options={"state": ...})`` restores it."""
        physics = np.empty(self._state_size - _CONTROLLER_STATE)
        mujoco.mj_getState(self.model, self.data, physics, _STATE_SIG)
        return np.concatenate([physics, self._target_pos, self._target_mat.ravel(), [self._gripper_command]])

    def _set_state(self, state) -> None:
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self._state_size,):
            raise ValueError(f"state must have shape ({self._state_size},) (from get_state()), got {state.shape}")
        if not np.all(np.isfinite(state)):
            raise ValueError("state contains NaN or inf")
        mat = state[-10:-1].reshape(3, 3)
        if np.abs(mat @ mat.T - np.eye(3)).max() > 1e-6 or np.linalg.det(mat) < 0:
            raise ValueError(f"state's commanded orientation {mat.tolist()} is not a rotation matrix")
        command = float(state[-1])
        if not 0.0 <= command <= 1.0:
            raise ValueError(f"state's gripper command {command} is outside [0, 1]")
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_setState(self.model, self.data, state[:-_CONTROLLER_STATE], _STATE_SIG)
        self._target_pos, self._target_mat = state[-13:-10].copy(), mat.copy()
        self._gripper_command = command
        self._bad_physics_count = instability_count(self.data)
        mujoco.mj_kinematics(self.model, self.data)
        # camera and light poses: mj_resetData zeroed them and mj_setState does not compute
        # them, so images rendered from a restored state came from the world origin, unlit
        mujoco.mj_camlight(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)

    # -- placing a layout ------------------------------------------------------------------
    def _place(self, layout: placement.Layout) -> None:
        m, d, wm = self.model, self.data, self._wm
        mujoco.mj_resetData(m, d)
        self._bad_physics_count = 0
        d.qpos[wm.arm_qpos] = robot.HOME_JOINTS
        d.qpos[wm.finger_qpos] = robot.FINGER_OPEN
        d.ctrl[wm.arm_actuators] = robot.HOME_JOINTS
        d.act[m.actuator_actadr[wm.arm_actuators]] = robot.HOME_JOINTS  # the filtered set points
        self._gripper_command = 1.0
        d.ctrl[wm.gripper_actuator] = robot.finger_target(self._gripper_command)
        for name, (x, y, z, yaw) in layout.items():
            adr = wm.object_qpos[name]
            d.qpos[adr:adr + 3] = (x, y, z)
            d.qpos[adr + 3:adr + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        mujoco.mj_forward(m, d)
        self._check_penetration()
        steps = round(SETTLE_TIME / m.opt.timestep)
        mujoco.mj_step(m, d, nstep=steps)
        self._check_physics()
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        self._target_pos = d.site_xpos[wm.ee_site].copy()
        self._target_mat = d.site_xmat[wm.ee_site].reshape(3, 3).copy()

    def _check_penetration(self) -> None:
        label, d = self._wm.geom_label, self.data
        for (g1, g2), dist in zip(d.contact.geom[: d.ncon].tolist(), d.contact.dist[: d.ncon].tolist()):
            if dist >= -MAX_PENETRATION:
                continue
            a, b = label[g1], label[g2]
            if a not in self._wm.object_body:
                a, b = b, a
            if a in self._wm.object_body:
                raise OverlapError(
                    f"layout[{a!r}] puts it {-dist * 1e3:.1f} mm deep into {b or 'the scenery'}; "
                    f"at most {MAX_PENETRATION * 1e3:.0f} mm is allowed"
                )

    # -- per step --------------------------------------------------------------------------
    def _leash(self, pos: np.ndarray, mat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The commanded pose kept inside the workspace box and within LEASH of the measured one."""
        d, wm = self.data, self._wm
        max_lead, max_angle = LEASH
        ee = d.site_xpos[wm.ee_site]
        pos = np.minimum(np.maximum(pos, self._workspace[0]), self._workspace[1])  # np.clip
        lead = pos - ee
        dist = np.linalg.norm(lead)
        if dist > max_lead:
            pos = ee + lead * (max_lead / dist)
        ee_mat = d.site_xmat[wm.ee_site].reshape(3, 3)
        turn = rotation_error(mat, ee_mat)
        angle = np.linalg.norm(turn)
        if angle > max_angle:
            mat = rotvec_to_mat(turn * (max_angle / angle)) @ ee_mat
        return pos, mat

    # -- observation and info --------------------------------------------------------------
    def _gripper_opening(self) -> float:
        q = self._finger_mean()
        return (q - robot.FINGER_CLOSED) / (robot.FINGER_OPEN - robot.FINGER_CLOSED)

    def _finger_mean(self) -> float:
        """The fingers' mean joint value (what numpy's mean of the two gives)."""
        fingers = self.data.qpos[self._wm.finger_qpos].tolist()
        return (fingers[0] + fingers[1]) / 2

    def _robot_obs(self) -> np.ndarray:
        d, wm = self.data, self._wm
        obs = np.empty(ROBOT_OBS_SIZE)
        obs[0:3] = d.site_xpos[wm.ee_site]
        obs[3:6] = mat_to_euler(d.site_xmat[wm.ee_site])
        obs[6] = self._gripper_opening()
        obs[7:13] = d.qpos[wm.arm_qpos]
        obs[13] = self._gripper_command
        return obs

    def _scene_obs(self) -> np.ndarray:
        d, wm = self.data, self._wm
        return np.concatenate([np.concatenate([d.xpos[wm.object_body[n]], d.xquat[wm.object_body[n]]])
                               for n in self.scene.objects])

    def _observation(self) -> dict[str, np.ndarray]:
        obs = {"robot_obs": self._robot_obs(), "scene_obs": self._scene_obs()}
        if self.obs_mode != "state":
            rgb, depth = self._render(("static",))["static"]
            obs["rgb_static"] = rgb
            if self.obs_mode == "rgbd":
                obs["depth_static"] = depth
        return obs

    def _contacts(self) -> tuple[dict[str, set[str]], dict[str, int]]:
        """What each object and the robot touch, and how many finger pads touch each object."""
        label, pads = self._wm.geom_label, self._wm.pad_geoms
        touching: dict[str, set[str]] = {name: set() for name in (*self.scene.objects, ROBOT_LABEL)}
        pad_hits: dict[str, set[int]] = {name: set() for name in self.scene.objects}
        # A plain loop: a step has a few dozen contacts, fewer than numpy's per-call overhead.
        for g1, g2 in self.data.contact.geom[: self.data.ncon].tolist():
            a, b = label[g1], label[g2]
            if a in touching and b:
                touching[a].add(b)
            if b in touching and a:
                touching[b].add(a)
            if g1 in pads and b in pad_hits:
                pad_hits[b].add(g1)
            if g2 in pads and a in pad_hits:
                pad_hits[a].add(g2)
        return touching, {name: len(hits) for name, hits in pad_hits.items()}

    def current_info(self) -> dict[str, Any]:
        """The ``info`` of the current state, as ``reset`` and ``step`` return it (for privileged
        agents and tools that need it between steps)."""
        return self._info()

    def _info(self) -> dict[str, Any]:
        d, wm = self.data, self._wm
        touching, pad_hits = self._contacts()
        robot_contacts = touching.pop(ROBOT_LABEL)
        objects = {}
        for name in self.scene.objects:
            body, dof = wm.object_body[name], wm.object_dof[name]
            objects[name] = {
                "pos": d.xpos[body].copy(),
                "quat": d.xquat[body].copy(),
                "lin_vel": d.qvel[dof:dof + 3].copy(),
                # free-joint angular velocity is in the body frame; report it in the world frame
                "ang_vel": d.xmat[body].reshape(3, 3) @ d.qvel[dof + 3:dof + 6],
            }
        ee_quat, target_quat = np.empty(4), np.empty(4)
        mujoco.mju_mat2Quat(ee_quat, d.site_xmat[wm.ee_site])
        mujoco.mju_mat2Quat(target_quat, self._target_mat.ravel())
        return {
            "objects": objects,
            "contacts": {name: tuple(sorted(s)) for name, s in touching.items()},
            "grasped": {name: hits == 2 for name, hits in pad_hits.items()},
            "robot_contacts": tuple(sorted(robot_contacts)),
            "robot": {
                "ee_pos": d.site_xpos[wm.ee_site].copy(),
                "ee_quat": ee_quat,
                "pinch_pos": d.site_xpos[wm.pinch_site].copy(),
                "gripper_gap": 2 * self._finger_mean(),
                "joints": d.qpos[wm.arm_qpos].copy(),
                "gripper_command": self._gripper_command,
                "target_pos": self._target_pos.copy(),
                "target_quat": target_quat,
            },
        }
