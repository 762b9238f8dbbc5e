# The simulated drawing world of seed 000 (vsa_cube_sim node, experiments/drawing_trials.py).
# ROS 2 parameter YAML. Lengths in mm and angles in degrees here (as in the paper); converted to
# SI once, at load (vsa_cubebot_control/sim/world.py). The arm (DH, circle, plane) comes from
# config/vsa_cubebot_arm.yaml (with the link masses) and the modules (springs, presets) from
# config/vsa_cube.yaml.
# Every default is explained in doc/simulation.md ("Defaults and why").
vsa_cube_sim:
  ros__parameters:
    rate_hz: 200.0                 # simulation / publishing rate; 2x the qb packages' 100 Hz joint states
    pen:
      radius_mm: 6.0               # felt tip radius, seed 000 sec. V
    surface:
      type: wavy                   # wavy | file
      file: ''                     # type file: height map (.csv in mm with '# x0/y0/dx/dy = <mm>'
                                   # header lines, or .npz x, y, z in m), relative to this folder
      waviness_height_mm: 11.7     # W_h, peak to trough (seed 000 sec. V)
      waviness_spacing_mm: 28.6    # W_s, spacing between peaks (seed 000 sec. V)
      angle_deg: 0.0               # pattern rotation about the plane normal
      phase_mm: [0.0, 0.0]         # a peak sits here (plane x, y from the circle centre)
    # Height (mm) of the commanded pen tip (the drawing plane of the circle) above the surface's
    # mean plane; the surface is placed at -reference_height relative to the drawing plane.
    # Default: 1.65 mm below the troughs (-W_h/2 - 1.65), the highest setting at which the
    # compliant (optimised) arm stays in contact in every trough (see doc/simulation.md).
    reference_height_mm: -7.5
    contact:
      friction_coefficient: 0.3    # felt on paper tape; not in the paper (assumed)
      stick_velocity_mm_s: 1.0     # friction regularisation: below this sliding speed the tip sticks
      barrier_distance_mm: 0.1     # non-penetration barrier acts within this clearance
      barrier_stiffness_n_per_m: 2000.0   # barrier scale: ~1 N at ~25 um clearance
      contact_threshold_n: 0.01    # in_contact when the normal force reaches 1 gram-force
    gravity:
      enabled: true
      vector: [0.0, -9.81, 0.0]    # m/s^2, base frame: up = +y0 = drawing-plane normal
    module_servo:
      bandwidth_hz: 8.0            # first-order motor position loop (assumed)
      speed_limit_rad_s: 6.0       # motor speed limit (assumed)
    solver:
      torque_tolerance_nm: 1.0e-5  # quasi-static equilibrium residual (~1 um at the pen)
      max_iterations: 80            # per step; a snap (pen slipping off a crest) may need many
    dynamics:
      enabled: false               # false: quasi-static rest per step (the paper's model); true: implicit
                                   # Euler with the link inertias (Pinocchio CRBA) and joint damping
      joint_damping_nms_per_rad: 0.05   # viscous damping on each shaft (assumed), dynamics only
    # Feed-forward gravity compensation of the equilibrium references (used by the trial runner
    # and the module bridge, not by the simulated physics).
    gravity_compensation: true
