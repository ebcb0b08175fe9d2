"""Which of our keys become which LeRobot features, with their names, for each kind of collection.

CALVIN play data (``collection.json`` ``"format": "calvin"``, or CALVIN's own files):

    rgb_static   -> observation.images.static        video (H, W, 3)
    rgb_gripper  -> observation.images.gripper       video (H, W, 3)
    robot_obs    -> observation.state                15: TCP xyz, TCP euler xyz, gripper width,
                                                     7 joints, last gripper action
    scene_obs    -> observation.environment_state    24: door, drawer, button, switch, bulb, LED,
                                                     red, blue and pink block poses
    rel_actions  -> action                           7: dx dy dz droll dpitch dyaw gripper (+-1)
    actions      -> absolute_action                  7: TCP pose reached at t+1 and the gripper
                                                     (not "action..."-named, so LeRobot policies,
                                                     which take every such feature as an action,
                                                     leave it alone)

bridge-like WidowX demonstrations (``"format": "bridge"``):

    rgb_static   -> observation.images.static
    robot_obs    -> observation.state                14: EE xyz, EE euler xyz, gripper opening,
                                                     6 joints, last gripper command
    actions      -> action                           7: BridgeData's dx dy dz droll dpitch dyaw and
                                                     the absolute gripper command (1 open)

(``scene_obs`` is left out: its length, 7 per object, changes from scene to scene, and a LeRobot
feature has one shape.) Video clips (``"format": "video"``): ``rgb_static`` alone, no action.
"""

from __future__ import annotations

from susie_bench.data import calvin_format

CALVIN_STATE_NAMES = (
    "tcp_x", "tcp_y", "tcp_z", "tcp_euler_x", "tcp_euler_y", "tcp_euler_z", "gripper_width",
    *(f"joint{i}" for i in range(1, 8)), "gripper_action",
)
CALVIN_SCENE_NAMES = (
    "sliding_door", "drawer", "button", "switch", "lightbulb", "green_light",
    *(f"{block}_block_{axis}" for block in calvin_format.OUR_BLOCK_ORDER
      for axis in ("x", "y", "z", "euler_x", "euler_y", "euler_z")),
)
CALVIN_ACTION_NAMES = ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper")
CALVIN_ABSOLUTE_ACTION_NAMES = ("tcp_x", "tcp_y", "tcp_z", "tcp_euler_x", "tcp_euler_y", "tcp_euler_z", "gripper")
WIDOWX_STATE_NAMES = (
    "ee_x", "ee_y", "ee_z", "ee_euler_x", "ee_euler_y", "ee_euler_z", "gripper_opening",
    "waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper_command",
)
WIDOWX_ACTION_NAMES = ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper")

STATIC = "observation.images.static"
GRIPPER = "observation.images.gripper"
STATE = "observation.state"
ENV_STATE = "observation.environment_state"
ACTION = "action"
ABSOLUTE_ACTION = "absolute_action"

# kind -> (fps, robot_type, [(our key, feature, names or None for images, required)])
KINDS = {
    "calvin": (30, "franka", [  # CALVIN's control rate (susie_bench.envs.calvin.scene.CONTROL_HZ)
        ("rgb_static", STATIC, None, True),
        ("rgb_gripper", GRIPPER, None, False),
        ("robot_obs", STATE, CALVIN_STATE_NAMES, False),
        ("scene_obs", ENV_STATE, CALVIN_SCENE_NAMES, False),
        ("rel_actions", ACTION, CALVIN_ACTION_NAMES, True),
        ("actions", ABSOLUTE_ACTION, CALVIN_ABSOLUTE_ACTION_NAMES, False),
    ]),
    "bridge": (5, "widowx", [  # BridgeData's 5 Hz (susie_bench.envs.widowx.scene.CONTROL_PERIOD)
        ("rgb_static", STATIC, None, True),
        ("robot_obs", STATE, WIDOWX_STATE_NAMES, False),
        ("actions", ACTION, WIDOWX_ACTION_NAMES, True),
    ]),
    "video": (5, None, [  # the clips' frames are taken at 5 Hz like the robot data; no robot
        ("rgb_static", STATIC, None, True),
    ]),
}

# import-data's default feature -> our key, for a dataset that is not our export (whose sidecar
# says how it was made): our own names, CALVIN's meaning.
DEFAULT_IMPORT_MAP = {feature: key for key, feature, _, _ in KINDS["calvin"][2]}
# Keys a CALVIN-layout frame may hold that import-data can fill.
OUR_KEYS = ("actions", "rel_actions", "robot_obs", "scene_obs", "rgb_static", "rgb_gripper")
IMAGE_KEYS = ("rgb_static", "rgb_gripper")
