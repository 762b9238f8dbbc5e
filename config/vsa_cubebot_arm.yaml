# VSA-CubeBot arm, circle task and stiffness design (seed 000). ROS 2 parameter YAML, read by the
# trajectory planner / stiffness optimiser nodes and by `vsa-cubebot plan`. Lengths in mm and
# angles in degrees here (as in the paper); converted to SI once, at load.
/**:
  ros__parameters:
    arm:
      joint_names: [cube1_shaft_joint, cube2_shaft_joint, cube3_shaft_joint, cube4_shaft_joint]
      dh:
        convention: standard          # A_i = Rz(q_i + theta_offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)
        alpha_deg: [-90.0, 90.0, -90.0, 0.0]   # seed 000, Table I
        a_mm: [0.0, 0.0, 0.0, 170.0]
        d_mm: [0.0, 0.0, 160.0, 0.0]
        theta_offset_deg: [0.0, 0.0, 0.0, 0.0]
      # Joint stiffness bounds b_l, b_u (Nm/rad). Default: vsa_cube.usable_stiffness_min/max of
      # config/vsa_cube.yaml (the same keys the preset lookup reads). Per-joint override:
      # stiffness_min: [3.35, 3.35, 3.35, 3.35]
      # stiffness_max: [11.59, 11.59, 11.59, 11.59]
      links:                        # assumed masses (no source gives the VSA-Cube's), see doc/simulation.md;
                                    # read by the simulator, the module bridge (gravity compensation on the
                                    # real arm too), the drawing-error objective and the URDF
        mass_kg: [0.20, 0.20, 0.25, 0.25]
        # centre of mass of link i in DH frame i, mm (x, y, z per link): module 2 at the shoulder,
        # module 3 40 mm along the upper arm, module 4 at the elbow, gripper module + pen 50 mm
        # before the pen tip along the forearm
        com_mm: [0.0, 0.0, 0.0,  0.0, 0.0, 40.0,  0.0, 0.0, 0.0,  -50.0, 0.0, 0.0]
    circle:
      centre_mm: [265.0, 0.0, 0.0]    # p_c of seed 000, base frame
      radius_mm: 45.0
      plane_normal: [0.0, 1.0, 0.0]   # drawing plane y0 = 0; the pen (tool z) points along -normal
      points: 100                     # samples over one period (>= 2)
      period_s: 10.0                  # not given in the paper
      elbow: 1                        # IK branch: +1 or -1 (side of the elbow, kept all along)
    stiffness_design:
      sigma_ratio: 10.0               # sigma_max / sigma_min of eq. (15)-(17), > 1
      sigma_min_n_per_m: 0.0          # free scale of eq. (17), N/m; 0 = the single scale whose CT
                                      # target best fits the feasible optimum. Plain CT: it only
                                      # scales F; conservative CT: it weighs Sigma_d against K_g
      contact_force_n: 0.0            # > 0: conservative congruence (footnote 1), pen pressing
                                      # on the surface with this force (N) along the pen axis
      friction_coefficient: 0.0       # Coulomb friction paper/pen, with contact_force_n > 0
