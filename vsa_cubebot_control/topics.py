"""The package's topic contract (msg_docs/): every topic name its nodes, analysis, viewers and
experiments use, and the QoS each is published with.

One name per topic, written here only (test_layout checks it): nodes publish and subscribe with
these, the demo records them, analysis/ and viz/ look them up in bags. Each topic has its page in
msg_docs/ (the page of ``/a/b`` is ``a__b.md``). :data:`CONTRACT_QOS` is used where discovery cannot
tell (a recorder subscribing before the publisher is seen); the nodes themselves pass these
profiles when they create their publishers.
"""

from typing import Dict

from .transport import QoS

# ---- ROS 2 conventions (robot_state_publisher, ros2_control, rosgraph)
CLOCK = '/clock'
JOINT_STATES = '/joint_states'
DIAGNOSTICS = '/diagnostics'
ROBOT_DESCRIPTION = '/robot_description'
TF = '/tf'
TF_STATIC = '/tf_static'
EFFORT_COMMANDS = '/effort_controller/commands'   # the default controller_name's ForwardCommandController

# ---- circle-drawing graph (seed 000)
DESIRED_PATH = '/circle/desired_path'
EQUILIBRIUM_TRAJECTORY = '/circle/equilibrium_trajectory'
STIFFNESS_TRAJECTORY = '/circle/stiffness_trajectory'
PRESET_TRAJECTORY = '/circle/preset_trajectory'
MODULE_COMMAND = '/vsa_cubes/command'
MODULE_MEASUREMENTS = '/vsa_cube_sim/measurements'
PEN_TIP = '/vsa_cube_sim/pen_tip'
CONTACT_WRENCH = '/vsa_cube_sim/contact_wrench'
IN_CONTACT = '/vsa_cube_sim/in_contact'
DRAWING_SCENE = '/drawing_markers/scene'
DRAWING_LIVE = '/drawing_markers/live'
TRACKING_ERROR = '/drawing_markers/tracking_error'

# ---- Cartesian stiffness servo (seed 001)
TARGET_POSE = '/cartesian_stiffness_servo/target_pose'
TARGET_STIFFNESS = '/cartesian_stiffness_servo/target_stiffness'
CURRENT_POSE = '/cartesian_stiffness_servo/current_pose'
COMMANDED_WRENCH = '/cartesian_stiffness_servo/commanded_wrench'
FT_WRENCH = '/ft_sensor/wrench'
SERVO_MARKERS = '/servo_markers/markers'

# ---- managed nodes: rcl_lifecycle's ``~/transition_event`` (transport/lifecycle_services.py publishes it)
SERVO_TRANSITION_EVENT = '/cartesian_stiffness_servo/transition_event'
BRIDGE_TRANSITION_EVENT = '/module_bridge/transition_event'

#: Topic -> QoS of the contract (msg_docs/<topic>.md); other topics: QoS.STREAM.
CONTRACT_QOS: Dict[str, QoS] = {
    DESIRED_PATH: QoS.PLAN, EQUILIBRIUM_TRAJECTORY: QoS.PLAN,
    STIFFNESS_TRAJECTORY: QoS.PLAN, PRESET_TRAJECTORY: QoS.PLAN,
    MODULE_COMMAND: QoS.COMMAND,
    TARGET_POSE: QoS.COMMAND,
    TARGET_STIFFNESS: QoS.COMMAND,
    EFFORT_COMMANDS: QoS.COMMAND,
    CLOCK: QoS.CLOCK,
    ROBOT_DESCRIPTION: QoS.PLAN, TF_STATIC: QoS.PLAN, TF: QoS.TF,
    DRAWING_SCENE: QoS.PLAN,
}
