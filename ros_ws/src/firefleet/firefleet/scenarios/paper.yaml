# The paper's simulation study (Niu & Notomista, DARS 2026, Sec. 5; SPEC §3).
# ROS 2 parameter-file layout: every node reads this file with --params-file, and the batch
# simulator reads the same file. Keys left out take their documented defaults
# (`firefleet scenario --scenario paper` prints every parameter with its unit).
/**:
  ros__parameters:
    run:
      name: paper
      duration_s: 50.0
      dt_s: 0.05
      seed: 0
    grid:
      side_m: 4.0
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
    regions:
      deploy_low_K: 330.0
      unsafe_K: 600.0
      ignite_K: 475.0
