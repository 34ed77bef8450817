# The stack on the official ROS 2 Jazzy image, built with colcon as on a robot's computer:
# rclpy and the message packages from ROS apt, the maths libraries from the pinned pip lock.
# Build from the repository root:
#   docker build -f docker/jazzy.Dockerfile -t firefleet:jazzy .
# Then either one container per node (docker/compose.yaml), or a shell:
#   docker run --rm -it firefleet:jazzy bash
#   ros2 launch firefleet mission.launch.py drones:=4
FROM ros:jazzy-ros-base

RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-pip python3-venv \
       ros-jazzy-common-interfaces ros-jazzy-rmw-fastrtps-cpp \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /ws
# The pinned numerical stack (no ros-jazzy-* wheels: rclpy comes from apt here). A venv that
# sees the system site-packages keeps apt's rclpy importable beside pip's numpy/scipy/osqp.
COPY requirements.txt /tmp/requirements.txt
RUN python3 -m venv --system-site-packages /opt/firefleet \
    && grep -v -E '^(ros-|colcon|catkin)' /tmp/requirements.txt > /tmp/requirements.robot.txt \
    && /opt/firefleet/bin/pip install --no-cache-dir -r /tmp/requirements.robot.txt
ENV PATH=/opt/firefleet/bin:$PATH
COPY ros_ws/src /ws/src
RUN . /opt/ros/jazzy/setup.sh && colcon build --symlink-install \
    && rm -rf build log

# Discovery between containers over UDP on the compose network (Fast DDS's shared memory
# needs one /dev/shm); analytics of the rerun viewer off.
ENV ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET \
    FASTDDS_BUILTIN_TRANSPORTS=UDPv4 \
    RERUN_TELEMETRY_ENABLED=false
COPY docker/ros_entrypoint.sh /ros_entrypoint.sh
ENTRYPOINT ["/ros_entrypoint.sh"]
CMD ["bash"]
