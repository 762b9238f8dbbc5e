# Parameters of node torque_arm_sim (ROS 2 parameter YAML). SI units.
# Defaults: the K-1607 with drive armature and the paper's stiction breakaway levels
# (~22 Nm joint 1 .. ~2 Nm joint 7; values in between and Coulomb / viscous are ASSUMED,
# see config/nist_servo.yaml). See doc/servo_nodes.md.
torque_arm_sim:
  ros__parameters:
    arm: k1607
    arm_config: ''                  # read-only: arm set-up file like config/nist_servo.yaml; '' = installed
    armature: true
    joints: [joint1, joint2, joint3, joint4, joint5, joint6, joint7]
    controller_name: effort_controller
    base_frame: base_link
    physics_rate_hz: 1000.0         # >= 1000
    publish_rate_hz: 1000.0         # joint states (<= physics rate)
    tick_rate_hz: 1000.0            # timer (<= physics rate): physics steps in bunches below it
    max_catch_up_steps: 20
    command_timeout: 0.1            # s: then zero torque + diagnostic
    brake_until_first_command: true
    initial_configuration: figure3  # figure3 | figure4 | third (config/nist_servo.yaml)
    initial_positions: [0.0]        # one value per joint overrides initial_configuration
    friction: true
    friction_viscous: [20.0, 20.0, 10.0, 10.0, 3.0, 3.0, 1.0]        # Nm s/rad
    friction_coulomb: [13.2, 13.2, 6.0, 6.0, 2.7, 2.7, 1.2]          # Nm
    friction_stiction: [22.0, 22.0, 10.0, 10.0, 4.5, 4.5, 2.0]       # Nm breakaway
    torque_offset: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]               # Nm
    pedestal_clamp: false
    clamp_stiffness: [3.0e+6, 3.0e+6, 3.0e+6, 3.0e+5, 3.0e+5, 3.0e+5]  # N/m, Nm/rad
    latency_file: ''
    diagnostics_rate_hz: 2.0
