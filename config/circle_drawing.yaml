# Parameters of the VSA-CubeBot circle-drawing graph (seed 000), ROS 2 parameter YAML.
# Used by launch/circle_drawing.launch.py (ROS 2) and `vsa-cubebot launch circle_drawing` /
# `vsa-cubebot demo` (dds backend). Arm geometry, link masses and stiffness-design defaults live in
# config/vsa_cubebot_arm.yaml, module data in config/vsa_cube.yaml ('' below = the installed file).
# Lengths in mm and angles in degrees where the key says so; everything else SI.
trajectory_planner:
  ros__parameters:
    arm_config: ''
    circle:
      centre_mm: [265.0, 0.0, 0.0]   # seed 000: p_c = [265 0 0] mm, base frame
      radius_mm: 45.0                # seed 000: 45 mm
      plane_normal: [0.0, 1.0, 0.0]  # the plane y0 = 0 containing the shoulder
      points: 100
      period_s: 10.0                 # not given in the paper
      elbow: 1

stiffness_optimizer:
  ros__parameters:
    arm_config: ''
    plane_normal: [0.0, 1.0, 0.0]    # must match trajectory_planner circle.plane_normal
    sigma_ratio: 10.0                # sigma_max / sigma_min of Sigma_d (eq. (17))
    sigma_min_n_per_m: 0.0           # 0 = fitted to the feasible optimum
    objective: sec_beta              # sec_beta (seed 000 eq. (20)) | drawing_error (doc/stiffness_design.md)
    world_config: ''                 # drawing_error: surface statistics, gravity, pen ('' = config/vsa_cube_sim.yaml)
    vsa_config: ''                   # drawing_error: module springs ('' = config/vsa_cube.yaml)

preset_lookup:
  ros__parameters:
    vsa_config: ''

module_bridge:
  ros__parameters:
    rate_hz: 200.0                   # command rate (Hz)
    modules: sim                     # sim (vsa_cube_sim over topics) or serial (RS-485 bus)
    port: ''                         # serial: /dev/ttyUSB0 or a pty
    baudrate: 2000000
    bus_timeout_s: 0.02              # serial: wait for one reply
    bus_failures_for_error: 3        # serial: consecutive failed replies before a module is ERROR
    repeat: true                     # repeat the circle
    fixed_stiffness_nm_per_rad: 0.0  # 0 = the optimiser's presets; 3.35..11.59 = one stiffness for all (trials I/II)
    gravity_compensation: true       # shift the equilibria by the gravity sag at the commanded preset
    module_timeout_s: 0.5            # no measurement for this long (node clock) -> module ERROR
    diagnostics_period_s: 0.5
    vsa_config: ''
    arm_config: ''                   # chain and link masses ('' = config/vsa_cubebot_arm.yaml)
    world_config: ''                 # gravity vector for the compensation ('' = config/vsa_cube_sim.yaml)
    autostart: true                  # lifecycle: configure + activate at start (false: ros2 lifecycle set)

vsa_cube_sim:
  ros__parameters:
    # The simulated world's physics (pen, surface, contact, gravity, module servos, solver; the link
    # masses are the arm's: arm_config) is config/vsa_cube_sim.yaml (same node key, the defaults of these
    # parameters); any of its keys may be overridden here. Graph-level settings:
    world_config: ''
    arm_config: ''
    vsa_config: ''
    reference_height_mm: -7.5        # commanded pen tip (drawing plane) above the surface's mean plane
    step_mode: realtime              # realtime (rate_hz x real_time_factor) or lockstep (one step per command)
    real_time_factor: 1.0
    publish_clock: false             # true: publish /clock (the others then use use_sim_time)
    lockstep_timeout_s: 0.5          # lockstep: step anyway after this much wall time without a command
    unresponsive_modules: [0]        # fault injection: 1-based module ids that stop answering (0 = none)
    unresponsive_after_s: 0.0        # ... from this sim time on
    publish_tf: false                # true: /robot_description, /tf_static and /tf (per pen tip) from the
                                     # simulator itself; then run no state_publisher (vsa-cubebot demo sets it)
    urdf_file: config/urdf/vsa_cubebot.urdf   # the URDF of publish_tf

state_publisher:
  ros__parameters:
    # /robot_description, /tf_static, /tf (robot_state_publisher's contract) from this URDF + /joint_states
    urdf_file: config/urdf/vsa_cubebot.urdf   # share-relative or absolute; or robot_description: <URDF text>
    publish_frequency: 200.0        # Hz of joint-state time: every 200 Hz joint state of the bridge

drawing_markers:
  ros__parameters:
    # RViz / Foxglove markers of the drawing task (msg_docs/drawing_markers__*.md). The surface is
    # placed as vsa_cube_sim places it: give both the same reference_height_mm (default: the one of
    # config/vsa_cube_sim.yaml); the demo passes its value to both.
    publish_rate_hz: 20.0           # live markers per second of sim time
    stiffness_rate_hz: 5.0          # of those, live stiffness ellipsoids per second of sim time
    ellipsoid_points: 12            # planned / desired stiffness ellipsoids along the circle
    ellipsoid_scale_mm: 1.0         # ellipsoid semi-axis = this x sqrt(stiffness eigenvalue in N/m)
