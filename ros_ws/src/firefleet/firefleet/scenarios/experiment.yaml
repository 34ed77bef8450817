# The paper's hardware experiment (Niu & Notomista, DARS 2026, Sec. 6), in the built-in
# simulator: a 3.5 m x 3.5 m cage, the simulation study's fires and charger, 4 drones with a
# 1.1 m detection radius and a 0.7 m collision radius, 110 s. As in the paper, R1 (drone 0)
# starts low on battery next to the charger and R3 (drone 2) isolated, far from the fire.
# Everything not set here is the simulation study's (paper.yaml).
# ROS 2 parameter-file layout: every node reads this file with --params-file, and the batch
# simulator reads the same file. Keys left out take their documented defaults
# (`firefleet scenario --scenario paper` prints every parameter with its unit).
/**:
  ros__parameters:
    run:
      name: experiment
      duration_s: 110.0
      dt_s: 0.05
      seed: 0
    grid:
      side_m: 3.5
      cell_m: 0.1
      center_x_m: 0.0
      center_y_m: 0.0
    fire:
      # Mandel et al. (2008) with A and C_s scaled x8 (187.93 K/s, 0.1625 1/s) to the 4 m, 50 s
      # world; calibrated so that the uncontrolled fire dies at 45 +- 3 s (docs/fire_model.md).
      ambient_temperature_K: 300.0
      diffusivity_m2ps: 0.016
      heating_rate_Kps: 1503.44
      activation_temperature_K: 558.49
      cooling_coefficient_per_K: 4.8372e-5
      fuel_burn_rate_ps: 1.3
      wind_mps: [0.0, 0.0]
      ignition_x_m: [-0.3, -0.1, 0.5]
      ignition_y_m: [0.4, 0.0, -0.4]
      ignition_radius_m: 0.15
      ignition_temperature_K: 1200.0
      # The charging station stands on cleared ground: C and a 0.3 m firebreak hold no fuel
      # (heat still diffuses in). Without it the uncontrolled fire burns over C at ~17 s and a
      # small team can no longer charge (docs/results.md).
      clearing_x_m: [-1.2]
      clearing_y_m: [-1.2]
      clearing_radius_m: [0.8]
      # Water: the spray kernel's width also sets how far a drone's water density reaches,
      # i.e. how far the CLF draws a drone towards the fire (about 4 sqrt(sigma_s^2 + sigma_l^2)).
      spray_sigma_m: 0.3
      # kappa_w (the paper leaves it out): one drone at full flow, f_max kappa_w = 240 K/s at the
      # kernel's centre, outweighs the reaction heating of fully fuelled ground at the unsafe
      # threshold, A exp(-gamma / (T_high - T_a)) = 234 K/s: water can hold the band D.
      spray_cooling_K: 4800.0
    regions:
      deploy_low_K: 330.0
      unsafe_K: 600.0
      ignite_K: 475.0
    # Controller, battery, charger and sensing: starting points from the authors' earlier code
    # (SPEC §3), scaled to the 4 m field.
    controller:
      sigma_localization_m: 0.15
      motion_diffusion_m2ps: 0.001
      max_speed_mps: 0.5
      # A full tank lasts 1 / f_max = 20 s of spraying, as long as a full battery flies at full
      # speed: water and energy both send drones home.
      max_flow_ps: 0.05
      alpha_clf: 10.0
      clf_slack_weight: 100.0
      flow_weight: 20.0
      alpha_safety: 2.0
      safety_epsilon: 0.01
      alpha_energy: 0.5
      collision_radius_m: 0.7
      # Not the study's 0.1 m (paper.yaml): the margin was measured with ten drones on the
      # 4 m field, not in the cage, whose missions over DDS the tests and the fault suite fly.
      collision_margin_m: 0.0
    energy:
      # (E_full - E_min) / (c_2 + c_1 u_max^2) = 20 s of flight at full speed per charge, 40 s
      # hovering (c_2 alone): a drone flying at full speed needs two charging visits in 50 s,
      # one that hovers at the fire one (docs/results.md, Where the claims do not hold).
      motion_cost: 0.08
      hover_cost: 0.02
      min_energy: 0.1
      dock_energy: 0.8
      full_energy: 0.91
      initial_energy: 0.65
      charge_rate_ps: 0.5
      return_speed_mps: 0.3
    charger:
      center_m: [-1.2, -1.2]
      radius_m: 0.5
    sensing:
      detection_radius_m: 1.1
      certainty_decay_s: 5.0
    planner:
      # A search stops after this many RRT-Connect iterations, so that a plan is the same on
      # any machine (docs/planner.md, One plan); the seconds are only a slow machine's cap.
      max_plan_iterations: 4000
      max_plan_time_s: 0.25
      check_resolution_m: 0.025
      goal_margin_m: 0.1
      replan_period_s: 2.0
      deviation_tolerance_m: 0.3
      corridor_m: 0.4
      reached_m: 0.15
      # A drone riding its barrier at A's edge lies inside the planner's margin of one fine
      # cell, and its plans were refused there: it budgeted and flew an older path, one the
      # fire had crossed (most of the study's runs below E_min, docs/results.md). Within
      # 0.1 m it is joined to the nearest valid point and planned from there; a wider escape
      # (0.3 m) planned drones deep inside the margin and cost fire (docs/planner.md).
      escape_m: 0.1
      # Off: planning against the fire's spread saved a pair of drones on one side of the
      # fire, not the 10-drone teams, and cost fire with 4 drones; with the escape on, the
      # paper's teams of 2 and 4 had more runs below E_min with it, not fewer (docs/planner.md).
      front_reach: 0.0
      front_horizon_m: 0.5
    team:
      size: 4
      # R1 low on battery by C; R2 and R4 on either side of the fire; R3 in the far corner,
      # more than the detection radius from every ignition.
      start_x_m: [-0.8, -1.2, 1.3, 1.2]
      start_y_m: [-1.4, 0.8, 1.3, -1.3]
      start_energy: [0.3, 0.65, 0.65, 0.65]
