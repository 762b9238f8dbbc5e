"""The parameter table of ``cartesian_stiffness_servo``: the one source of names, defaults and ranges.

The node declares every parameter from :data:`PARAMETERS` (``ros2 param describe`` shows the
ranges); :class:`~vsa_cubebot_control.servo.servo.CartesianStiffnessServo` takes its defaults
and checks from it, :class:`~vsa_cubebot_control.servo.laws.Gains` and ``Limits`` their
defaults; ``config/cartesian_stiffness_servo.yaml`` and ``msg_docs/parameters/`` are tested
against it. Defaults: the Robotics Research K-1607 and the seed-001 dynamic-test gains (sec. 6).
Entries with ``default_from`` take their start value from the arm set-up (config/nist_servo.yaml)
or the URDF; their ``default`` is what the core uses without one.
"""

import math

from ..parameter_table import Param, ParameterTable

#: Largest gain accepted (stiffness and damping entries, N/m, Nm/rad, N s/m, ...): far beyond
#: any drive (seed 001 uses 3000..12000 N/m), small enough that K x and sums stay finite.
MAX_GAIN = 1e12

INF = math.inf

PARAMETERS = ParameterTable('cartesian_stiffness_servo', (
    # ---- read at start (the node's wiring)
    Param('arm', 'k1607', "arm model: 'k1607' (Robotics Research K-1607), 'panda' or a section of arm_config",
          read_only=True),
    Param('arm_config', '', 'arm set-up file in the layout of config/nist_servo.yaml (any 6/7-DOF URDF); '
          "'' = the installed one", read_only=True),
    Param('joints', None, 'joint names in command order', type='string_array', read_only=True,
          default_from='the URDF joint names'),
    Param('controller_name', 'effort_controller', 'ros2_control effort controller; commands go to '
          '/<controller_name>/commands', read_only=True),
    Param('reference_frame', 'base_link', 'frame_id of poses and world wrenches; target poses must use it '
          '(or an empty frame_id)', read_only=True),
    Param('tool_frame', 'tool', 'frame_id of wrenches in the tool error frame', read_only=True),
    Param('trigger', 'joint_state', "'joint_state' (one command per joint state) or 'timer' (rate_hz)",
          read_only=True),
    Param('rate_hz', 1000.0, 'timer rate (trigger timer) or watchdog rate', 'Hz', range=(1.0, 10000.0),
          read_only=True),
    Param('publish_divider', 10, 'publish commanded_wrench and current_pose every N-th cycle',
          range=(1, 1_000_000), read_only=True),
    Param('diagnostics_rate_hz', 10.0, 'diagnostics rate', 'Hz', range=(0.0, 1000.0), exclusive_min=True,
          read_only=True),
    Param('blend_time', 0.2, 'bumpless algorithm switch: the torque difference decays to zero over this time',
          's', range=(0.0, 3600.0), exclusive_min=True, read_only=True),
    Param('friction_compensation', True, 'add the model viscous + Coulomb friction torque (never stiction, '
          'as in the paper)', read_only=True),
    Param('autostart', True, 'lifecycle: configure at start and activate at the first joint state the servo accepts; '
          'false: unconfigured (no torque) until ros2 lifecycle set', read_only=True),
    # ---- changeable at run time (each one the core's: CartesianStiffnessServo.set_parameter)
    Param('algorithm', 'jacobian_transpose', 'control law: jacobian_transpose (6), augmented_jacobian_transpose '
          '(7), operational_space (8), cartesian_damping (9), dynamic_damping (11), joint_stiffness (2); or the '
          'equation number'),
    Param('stiffness', [12000.0, 12000.0, 12000.0, 1200.0, 1200.0, 1200.0], 'Cartesian stiffness Kp: 6 '
          f'diagonal or 36 row-major values, symmetric positive definite, entries of magnitude <= {MAX_GAIN:g}',
          'N/m x3, Nm/rad x3'),
    Param('joint_damping', 50.0, 'joint velocity gains Kv of laws (6) (7) (8): one per joint', 'Nm s/rad',
          range=(0.0, MAX_GAIN), type='double_array', default_from='the arm set-up (joint_damping)'),
    Param('damping_ratio', 0.7071, 'damping ratio zeta of laws (11) and (8)', range=(0.0, 5.0),
          exclusive_min=True),
    Param('cartesian_damping', [400.0, 400.0, 400.0, 40.0, 40.0, 40.0], 'Cartesian damping of law (9): 6 '
          'diagonal or 36 row-major values, symmetric positive definite', 'N s/m x3, Nm s/rad x3'),
    Param('joint_space_damping', 20.0, 'kv of law (2): damping torque -kv M qdot', '1/s', range=(0.0, MAX_GAIN),
          exclusive_min=True),
    Param('damping_update_cycles', 1, 'recompute the dynamic-damping matrix B of law (11) every n cycles '
          '(the paper: every 50-60 ms)', range=(1, 1_000_000)),
    Param('error_frame', 'world', "'world' (reference frame) or 'tool'"),
    Param('tool', [0.0] * 6, 'tool offset flange -> tool point: x y z (m) roll pitch yaw (rad), or x y z qw qx '
          'qy qz, or 16 row-major'),
    Param('reference', [0.0] * 6, 'reference offset reference frame -> base: same formats as tool'),
    Param('self_motion_stiffness', 2000.0, 'elbow-angle stiffness', 'Nm/rad', range=(0.0, MAX_GAIN),
          default_from='the arm set-up (self_motion.stiffness)'),
    Param('self_motion_damping', 50.0, 'elbow-angle damping', 'Nm s/rad', range=(0.0, MAX_GAIN),
          default_from='the arm set-up (self_motion.damping)'),
    Param('self_motion_target', math.nan, 'elbow-angle target; NaN = hold the elbow angle of the first joint '
          'state', 'rad'),
    Param('torque_limit', None, 'per-joint torque limits', 'Nm', range=(0.0, MAX_GAIN), exclusive_min=True,
          type='double_array', default_from='the URDF effort limits'),
    Param('torque_rate_limit', INF, 'torque-rate limit, all joints (.inf disables); the arm set-up gives '
          '10000 (K-1607), 990 (Panda, libfranka allows 1000)', 'Nm/s', range=(0.0, INF), exclusive_min=True,
          default_from='the arm set-up (torque_rate_limit)'),
    Param('max_translation_error', 0.2, 'largest translational error fed to the law; target jumps are clamped',
          'm', range=(0.0, INF), exclusive_min=True),
    Param('max_rotation_error', 0.6, 'largest rotational error fed to the law', 'rad', range=(0.0, INF),
          exclusive_min=True),
    Param('stale_timeout', 0.05, 'joint states older than this -> fallback (gravity + joint damping); the '
          'watchdog runs on arrival time', 's', range=(0.0, INF), exclusive_min=True),
    Param('max_future_stamp', 0.01, "joint states stamped more than this after this node's clock are rejected "
          'and counted (future_stamps)', 's', range=(0.0, 3600.0), exclusive_min=True),
    Param('position_margin', 0.2, 'joint positions beyond the URDF limits by more than this are non-physical '
          '-> fallback', 'rad', range=(0.0, INF), exclusive_min=True),
    Param('velocity_factor', 3.0, 'joint velocities beyond this many times the URDF velocity limits are '
          'non-physical -> fallback', range=(0.0, INF), exclusive_min=True),
    # ---- smooth commands (servo/command_filter.py), all off by default
    Param('target_time_constant', 0.0, 'first-order filter of target-pose changes, the orientation on the '
          'SO(3) geodesic; 0 = none', 's', range=(0.0, 3600.0)),
    Param('target_velocity_limit', INF, 'rate limit of the filtered target position (.inf = none)', 'm/s',
          range=(0.0, INF), exclusive_min=True),
    Param('target_angular_velocity_limit', INF, 'rate limit of the filtered target orientation (.inf = none)',
          'rad/s', range=(0.0, INF), exclusive_min=True),
    Param('stiffness_time_constant', 0.0, 'first-order filter of stiffness changes; 0 = none', 's',
          range=(0.0, 3600.0)),
    Param('stiffness_rate_limit', INF, 'rate limit of the translational stiffness entries (.inf = none)',
          'N/m/s', range=(0.0, INF), exclusive_min=True),
    Param('rotational_stiffness_rate_limit', INF, 'rate limit of the rotational stiffness entries (.inf = none)',
          'Nm/rad/s', range=(0.0, INF), exclusive_min=True),
    # ---- null-space stiffness (servo/null_space.py) and joint-limit avoidance (servo/joint_limits.py), off
    Param('null_space_stiffness', [0.0], 'joint stiffness toward the rest posture, projected into the '
          'dynamically consistent null space: one value or one per joint; 0 = off; 7-DOF arms', 'Nm/rad',
          range=(0.0, MAX_GAIN)),
    Param('null_space_damping', [0.0], 'null-space joint damping: one value or one per joint', 'Nm s/rad',
          range=(0.0, MAX_GAIN)),
    Param('null_space_rest_is_start', True, 'the rest posture is the posture of the first joint state '
          '(false: null_space_rest)'),
    Param('null_space_rest', [0.0], 'rest posture when null_space_rest_is_start is false: one value or one '
          'per joint', 'rad', range=(-MAX_GAIN, MAX_GAIN)),
    Param('joint_limit_margin', 0.1, 'joint-limit avoidance acts within this distance of the URDF position '
          'limits (below half the smallest joint range)', 'rad', range=(0.0, 2 * math.pi)),
    Param('joint_limit_stiffness', [0.0], 'repulsive stiffness inside the margin: one value or one per joint; '
          '0 = off', 'Nm/rad', range=(0.0, MAX_GAIN)),
    Param('joint_limit_damping', [0.0], 'damping of motion toward the limit inside the margin: one value or '
          'one per joint', 'Nm s/rad', range=(0.0, MAX_GAIN)),
    Param('cap_torque_at_effort_limit', True, 'torque_limit is capped at the URDF effort limits (the core '
          'alone: off)'),
    Param('activation_ramp_s', 0.5, 'lifecycle activate: the stiffness ramps from 0 to the commanded one over '
          'this time (smoothstep; 0 = at once)', 's', range=(0.0, 60.0)),
    Param('deactivation_ramp_s', 0.0, 'lifecycle deactivate: the torque ramps from the law\'s into the gravity + '
          'damping hold over this time (smoothstep; 0 = hold at once)', 's', range=(0.0, 60.0)),
))
