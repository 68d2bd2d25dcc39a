#!/usr/bin/env bash
# The main job: the paper's 30-agent manipulator network as a distributed system on ROS 2:
# 34 processes (30 followers, leader, link-fault injector, monitor, lockstep clock), then the
# centralized simulation of the same link schedule, their comparison, and the figures.
#   scripts/run_demo.sh [--scenario NAME|FILE] [--seed N] [--horizon S] [--out DIR]
#                       [--agents-per-process K] [--protocol ntm|plain|hybrid] [--live [PORT]]
#                       [--plant internal|nodes]
#   (defaults: paper_manipulators_30, 1, 30 s, a new runs/demo/<scenario>-<time> that
#   runs/demo/latest points at (a given --out must not hold a run), one process per follower, the
#   scenario's protocol; the other two protocols are simulated on the same links for versus.png;
#   observer_manipulators_30 runs the distributed observer of Sec. 5.2 the same way;
#   --agents-per-process 10 hosts ten followers per process in one vectorized core;
#   --live serves the run to Foxglove on ws://127.0.0.1:8765 or PORT while it goes, and the
#   report then has network.gif)
# 44-59 s on an otherwise idle 2-core machine, about two minutes while other jobs share it
# (docs/performance.md); less with --agents-per-process 10.
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
scenario=paper_manipulators_30
seed=1
horizon=30
out=
per_process=1
protocol=
live=()
plant=internal
while [ $# -gt 0 ]; do
  case "$1" in
    --scenario) scenario=$2; shift 2 ;;
    --seed) seed=$2; shift 2 ;;
    --horizon) horizon=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --agents-per-process) per_process=$2; shift 2 ;;
    --protocol) protocol=$2; shift 2 ;;
    --live)
      if [[ ${2:-} =~ ^[0-9]+$ ]]; then live=(--live "$2"); shift 2; else live=(--live); shift; fi ;;
    --plant) plant=$2; shift 2 ;;
    -h|--help) sed -n 2,17p "$0"; exit 0 ;;
    *) echo "run_demo.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
# VENV= (default .venv/) and PYTHON= as for scripts/setup_env.sh.
VENV=$(realpath -m "${VENV:-$repo/.venv}")
export VENV
if [ -n "$out" ] && [ -n "$(ls -A "$out" 2>/dev/null)" ]; then
  # Another run's results stay as they are.
  echo "run_demo.sh: --out $out holds a run already; nothing was written: give another" \
    "--out, or none for a new runs/demo/<scenario>-<time>" >&2
  exit 2
fi
bash "$repo/scripts/setup_env.sh"
if [ -z "$out" ]; then
  out=$("$VENV/bin/python" -m mas_sync_ros.core.rundir "$repo/runs/demo" "$(basename "$scenario" .yaml)")
fi
# The run in the background with signals forwarded: a SIGTERM or SIGINT to this script
# reaches the spawner, which stops every node by PID.
bash "$repo/scripts/spawn_agents.sh" --scenario "$scenario" --seed "$seed" --horizon "$horizon" \
  --agents-per-process "$per_process" ${protocol:+--protocol "$protocol"} "${live[@]}" \
  --plant "$plant" \
  --out "$out/distributed" &
spawner=$!
trap 'kill -TERM "$spawner" 2>/dev/null; wait "$spawner"; exit 130' TERM INT
status=0
wait "$spawner" || status=$?
trap - TERM INT
# 3: the run ended but is degraded (its last line said why); compare and plot it anyway, and
# exit 3 at the end.  Anything else non-zero: nothing worth comparing.
if [ "$status" -ne 0 ] && [ "$status" -ne 3 ]; then exit "$status"; fi
mas="$VENV/bin/mas-sync"
ran=$("$VENV/bin/python" -c \
  'import json, sys; print(json.load(open(sys.argv[1]))["protocol"])' \
  "$out/distributed/summary.json")
simulate() {  # protocol, output directory: the same links, simulated centrally
  "$mas" simulate "$scenario" --seed "$seed" --set "horizon=$horizon" --quiet \
    --set "protocol=$1" --schedule "$out/distributed/links.json" --out "$2" > /dev/null
}
# The run's protocol (for the comparison) and the other two (drawn with the distributed run
# in versus.png), side by side: each is one Python process, mostly start-up and one core.
sims=()
simulate "$ran" "$out/simulated" & sims+=($!)
against=()
for other in ntm plain hybrid; do
  if [ "$other" != "$ran" ]; then
    simulate "$other" "$out/$other" & sims+=($!)
    against+=(--against "$out/$other")
  fi
done
for sim in "${sims[@]}"; do wait "$sim"; done
"$mas" report "$out/distributed" "${against[@]}" ${live[0]:+--animate} > /dev/null &
report=$!
"$mas" compare "$out/distributed" "$out/simulated" --plot "$out/difference.png" || true
wait "$report"
echo "figures: $out/distributed/report/*.png (versus.png: the $ran run and the other two" \
  "protocols simulated on the same links)"
echo "bag: $out/distributed/bag (rosbag2, MCAP; open it in Foxglove or PlotJuggler)"
echo "run directories: $out/distributed (the ROS run) and $out/simulated"
echo "mas-sync: $mas (source $VENV/bin/activate puts it on the PATH)"
if [ "$status" -eq 3 ]; then echo "the distributed run is DEGRADED (see above)"; fi
exit "$status"
