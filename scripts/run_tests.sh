#!/usr/bin/env bash
# The project's test command: sets up the venv (.venv/, or VENV=) if needed, then runs the suite.
#   scripts/run_tests.sh [pytest args...]
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# VENV= (default .venv/) and PYTHON= as for scripts/setup_env.sh.
VENV=$(realpath -m "${VENV:-$repo/.venv}")
export VENV
bash "$repo/scripts/setup_env.sh"
cd "$repo"
# Any ROS process a test may start stays on loopback and on its own domain.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( ($$ % 90) + 5 ))}
unset ROS_LOCALHOST_ONLY ROS_STATIC_PEERS ROS_DISCOVERY_SERVER
# The package runs on Fast DDS only (mas_sync_ros/ros/dds.py): so do the tests' own processes.
export RMW_IMPLEMENTATION=rmw_fastrtps_cpp
exec "$VENV/bin/python" -m pytest -q "$@"
