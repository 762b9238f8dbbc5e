# Parameters of node cartesian_stiffness_servo (ROS 2 parameter YAML). SI units.
# Defaults: Robotics Research K-1607 and the seed-001 dynamic-test gains (sec. 6): translational
# stiffness 12000 N/m, rotational 1200 Nm/rad, self-motion 2000 Nm/rad / 50 Nm s/rad, zeta 0.7071,
# the paper's joint velocity gains. Every parameter, its range and unit: msg_docs/parameters/
# cartesian_stiffness_servo.md (generated from servo/parameters.py, which test_params_servo.py checks this file against).
cartesian_stiffness_servo:
  ros__parameters:
    arm: k1607                      # read-only: k1607 | panda | a section of arm_config
    arm_config: ''                  # read-only: arm set-up file like config/nist_servo.yaml (any 6/7-DOF URDF); '' = installed
    joints: [joint1, joint2, joint3, joint4, joint5, joint6, joint7]   # read-only, command order
    controller_name: effort_controller   # read-only: commands on /effort_controller/commands
    reference_frame: base_link      # read-only
    tool_frame: tool                # read-only
    trigger: joint_state            # read-only: joint_state | timer
    rate_hz: 1000.0                 # read-only: timer rate (trigger timer) / watchdog rate
    publish_divider: 10             # read-only: wrench + pose every 10th cycle
    diagnostics_rate_hz: 10.0       # read-only
    blend_time: 0.2                 # read-only, s: bumpless algorithm switch
    friction_compensation: true     # read-only: model viscous + Coulomb, never stiction
    autostart: true                 # read-only: configure at start, activate at the first accepted joint state (lifecycle)
    algorithm: jacobian_transpose   # jacobian_transpose (6) | augmented_jacobian_transpose (7) |
                                    # operational_space (8) | cartesian_damping (9) | dynamic_damping (11) | joint_stiffness (2)
    stiffness: [12000.0, 12000.0, 12000.0, 1200.0, 1200.0, 1200.0]   # N/m x3, Nm/rad x3 (or 36 values)
    joint_damping: [600.0, 600.0, 400.0, 250.0, 70.0, 70.0, 50.0]    # Nm s/rad (the paper's Kv)
    damping_ratio: 0.7071
    cartesian_damping: [400.0, 400.0, 400.0, 40.0, 40.0, 40.0]       # N s/m, Nm s/rad (law 9)
    joint_space_damping: 20.0       # 1/s (law 2)
    damping_update_cycles: 1        # B of law (11) every n cycles
    error_frame: world              # world | tool
    tool: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]        # x y z (m) roll pitch yaw (rad)
    reference: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    self_motion_stiffness: 2000.0   # Nm/rad
    self_motion_damping: 50.0       # Nm s/rad
    # self_motion_target: 0.0       # rad; unset (default NaN) = hold the elbow angle of the first joint state
    torque_limit: [800.0, 800.0, 400.0, 400.0, 150.0, 150.0, 60.0]   # Nm (URDF effort limits, ASSUMED)
    torque_rate_limit: 10000.0      # Nm/s, all joints (.inf disables)
    max_translation_error: 0.2      # m
    max_rotation_error: 0.6         # rad
    stale_timeout: 0.05             # s
    max_future_stamp: 0.01          # s: joint states stamped further ahead of this node's clock are rejected
    position_margin: 0.2            # rad beyond the URDF joint limits -> non-physical -> fallback
    velocity_factor: 3.0            # x the URDF velocity limits -> non-physical -> fallback
    # smooth commands, null-space stiffness, joint limits (doc/servo_nodes.md "Smooth commands"): off
    target_time_constant: 0.0       # s, first order (orientation on the SO(3) geodesic); e.g. 0.2
    target_velocity_limit: .inf     # m/s; e.g. 0.2
    target_angular_velocity_limit: .inf   # rad/s; e.g. 0.5
    stiffness_time_constant: 0.0    # s; e.g. 0.2
    stiffness_rate_limit: .inf      # N/m/s; e.g. 30000.0
    rotational_stiffness_rate_limit: .inf   # Nm/rad/s; e.g. 3000.0
    null_space_stiffness: [0.0]     # Nm/rad toward the rest posture (one value or one per joint); e.g. [20.0]
    null_space_damping: [0.0]       # Nm s/rad
    null_space_rest_is_start: true  # rest posture = the first joint state's (false: null_space_rest)
    null_space_rest: [0.0]          # rad, one value or one per joint
    joint_limit_margin: 0.1         # rad from the URDF position limits
    joint_limit_stiffness: [0.0]    # Nm/rad inside the margin; e.g. [1000.0, 1000.0, 500.0, 500.0, 200.0, 200.0, 100.0]
    joint_limit_damping: [0.0]      # Nm s/rad
    cap_torque_at_effort_limit: true   # torque_limit capped at the URDF effort limits
    activation_ramp_s: 0.5          # s: on lifecycle activate the stiffness ramps 0 -> commanded (smoothstep)
    deactivation_ramp_s: 0.0        # s: on lifecycle deactivate the torque ramps law -> hold (0: hold at once)
