#!/bin/bash
# Source ROS 2 Jazzy and the workspace, then run the container's command.
set -e
. /opt/ros/jazzy/setup.bash
. /ws/install/setup.bash
exec "$@"
