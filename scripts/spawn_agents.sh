#!/usr/bin/env bash
# Start a distributed run: clock, leader, fault injector, monitor and N followers, each its
# own process started as `ros2 run mas_sync_ros <node>` would start it.
#
#   scripts/spawn_agents.sh [--agents N] [--scenario NAME|FILE] [--seed N] [--duration S]
#                           [--mode lockstep|realtime] [--real-time-factor F] [--horizon S]
#                           [--out DIR] [--agents-per-process K]
#                           [--nodes all|infra|agents:A-B[,...]] [--domain-id D]
#                           [--interface ADDRESS] [--peers ADDR[,ADDR...]]
#                           [--live [PORT]] [--live-address ADDRESS]
#
# Defaults: the 30 agents of paper_manipulators_30, seed 1, lockstep, the scenario's horizon,
# out a new runs/<scenario>-<time> (runs/latest points at it; an --out that holds a run is
# refused).  Builds the package with colcon into install/ when needed.  All DDS
# traffic stays on 127.0.0.1 (loopback-only Fast DDS profile) on a domain id of this run,
# unless --interface names another local address (then that one only; --peers: unicast
# discovery to the other hosts).  A run split over hosts: one spawner per host, each with
# --nodes for its part and the same --scenario, --seed, --mode, --horizon and --domain-id
# (python -m mas_sync_ros.spawner --help).  Arguments pass through unchanged.
# --live serves the run to Foxglove (ws://127.0.0.1:8765 by default) while it goes.
# Ctrl-C stops every child; the run directory keeps summary.json, trace.csv and links.json.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
# VENV= (default .venv/) and PYTHON= as for scripts/setup_env.sh.
VENV=$(realpath -m "${VENV:-$repo/.venv}")
export VENV
bash "$repo/scripts/setup_env.sh" >/dev/null
py="$VENV/bin/python"
cd "$repo"
# Rebuilds with colcon into install/ first when any source is newer than the install.
# Run as this script's name, so that its usage and errors name it (not cli.py).
exec "$py" -c 'import sys; sys.argv[0] = "spawn_agents.sh"; from mas_sync_ros.spawner.cli import main
sys.exit(main())' --prefix "$repo/install" --build-from "$repo" "$@"
