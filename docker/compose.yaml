# The 4-drone experiment mission, one container per node, on the firefleet:jazzy image
# (docker/jazzy.Dockerfile). Every node reads the shipped scenario with --params-file; each
# drone's nodes get its namespace and number. Start, and collect the summary in ./out:
#   docker build -f docker/jazzy.Dockerfile -t firefleet:jazzy .
#   docker compose -f docker/compose.yaml up --abort-on-container-exit
# The mission monitor starts the mission when every node is up, records it, writes
# out/compose_summary.json and exits, which stops the others (--abort-on-container-exit).
# Not run here (no Docker engine on the development machine): see README.

x-node: &node
  image: firefleet:jazzy
  environment:
    ROS_DOMAIN_ID: "42"
    RMW_FASTRTPS_PUBLICATION_MODE: SYNCHRONOUS
  networks: [fleet]
  # The vehicles and controllers (realtime_priority:=10, as firefleet mission sets it) may
  # run under SCHED_FIFO: Docker drops that capability unless given (docs/ros.md).
  cap_add: [SYS_NICE]

x-scenario: &scenario "/ws/install/firefleet/share/firefleet/scenarios/experiment.yaml"

services:
  fire:
    <<: *node
    command: [ros2, run, fire_env, fire_node, --ros-args, --params-file, *scenario,
              -p, team_size:=4]
  monitor:
    <<: *node
    volumes: ["../out:/ws/out"]
    command: [ros2, run, firefleet, mission_monitor, --ros-args, --params-file, *scenario,
              -p, team_size:=4, -p, duration_s:=110.0,
              -p, summary_path:=/ws/out/compose_summary.json]

  uav1_vehicle:
    <<: *node
    command: [ros2, run, px4_bridge, sim_vehicle, --ros-args, -r, __ns:=/uav1,
              --params-file, *scenario, -p, drone:=1, -p, team_size:=4,
              -p, realtime_priority:=10]
  uav1_controller:
    <<: *node
    command: [ros2, run, uav_density_controller, controller_node, --ros-args, -r, __ns:=/uav1,
              --params-file, *scenario, -p, drone:=1, -p, team_size:=4,
              -p, realtime_priority:=10]
  uav1_planner:
    <<: *node
    command: [ros2, run, charger_planner, planner_node, --ros-args, -r, __ns:=/uav1,
              --params-file, *scenario, -p, drone:=1, -p, team_size:=4]

  uav2_vehicle:
    <<: *node
    command: [ros2, run, px4_bridge, sim_vehicle, --ros-args, -r, __ns:=/uav2,
              --params-file, *scenario, -p, drone:=2, -p, team_size:=4,
              -p, realtime_priority:=10]
  uav2_controller:
    <<: *node
    command: [ros2, run, uav_density_controller, controller_node, --ros-args, -r, __ns:=/uav2,
              --params-file, *scenario, -p, drone:=2, -p, team_size:=4,
              -p, realtime_priority:=10]
  uav2_planner:
    <<: *node
    command: [ros2, run, charger_planner, planner_node, --ros-args, -r, __ns:=/uav2,
              --params-file, *scenario, -p, drone:=2, -p, team_size:=4]

  uav3_vehicle:
    <<: *node
    command: [ros2, run, px4_bridge, sim_vehicle, --ros-args, -r, __ns:=/uav3,
              --params-file, *scenario, -p, drone:=3, -p, team_size:=4,
              -p, realtime_priority:=10]
  uav3_controller:
    <<: *node
    command: [ros2, run, uav_density_controller, controller_node, --ros-args, -r, __ns:=/uav3,
              --params-file, *scenario, -p, drone:=3, -p, team_size:=4,
              -p, realtime_priority:=10]
  uav3_planner:
    <<: *node
    command: [ros2, run, charger_planner, planner_node, --ros-args, -r, __ns:=/uav3,
              --params-file, *scenario, -p, drone:=3, -p, team_size:=4]

  uav4_vehicle:
    <<: *node
    command: [ros2, run, px4_bridge, sim_vehicle, --ros-args, -r, __ns:=/uav4,
              --params-file, *scenario, -p, drone:=4, -p, team_size:=4,
              -p, realtime_priority:=10]
  uav4_controller:
    <<: *node
    command: [ros2, run, uav_density_controller, controller_node, --ros-args, -r, __ns:=/uav4,
              --params-file, *scenario, -p, drone:=4, -p, team_size:=4,
              -p, realtime_priority:=10]
  uav4_planner:
    <<: *node
    command: [ros2, run, charger_planner, planner_node, --ros-args, -r, __ns:=/uav4,
              --params-file, *scenario, -p, drone:=4, -p, team_size:=4]

networks:
  fleet: {}
