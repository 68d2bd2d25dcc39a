#!/usr/bin/env bash
# The main job: the paper's 30-agent manipulator network as a distributed system on ROS 2:
# 34 processes (30 followers, leader, link-fault injector, monitor, lockstep clock), then the
# centralized simulation of the same link schedule, and the comparison of the two.
#   scripts/run_demo.sh [--seed N] [--horizon S] [--out DIR]     (defaults: 1, 30 s, runs/demo)
# About 5 minutes on a 2-core machine (lockstep runs at a real-time factor of ~0.1 there).
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
seed=1
horizon=30
out="$repo/runs/demo"
while [ $# -gt 0 ]; do
  case "$1" in
    --seed) seed=$2; shift 2 ;;
    --horizon) horizon=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    -h|--help) sed -n 2,6p "$0"; exit 0 ;;
    *) echo "run_demo.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
bash "$repo/scripts/setup_env.sh"
rm -rf "$out"
bash "$repo/scripts/spawn_agents.sh" --seed "$seed" --horizon "$horizon" --out "$out/distributed"
mas="$repo/.venv/bin/mas-sync"
"$mas" simulate paper_manipulators_30 --seed "$seed" --set "horizon=$horizon" --quiet \
  --schedule "$out/distributed/links.json" --out "$out/simulated" > /dev/null
"$repo/.venv/bin/python" - "$out" <<'PY'
import json, sys
import numpy as np
from mas_sync_ros.core.tracefile import read_trace
out = sys.argv[1]
d = read_trace(f'{out}/distributed/trace.csv')
s = read_trace(f'{out}/simulated/trace.csv')
n = min(len(d['t']), len(s['t']))
diff = np.abs(d['error_norm'][:n, 1:] - s['error_norm'][:n, 1:])
summary = json.load(open(f'{out}/distributed/summary.json'))
print(f"distributed run: {summary['n_agents']} agents, {summary['simulated_s']:g} s, "
      f"final max error {summary['final_max_error']:.4g}, max error at "
      f"{ {k: round(v, 4) for k, v in summary['max_error_at'].items()} }, "
      f"missing records {sum(summary['missing_records'])}")
print(f'largest |error| difference distributed vs simulated over {n} records: '
      f'{np.nanmax(diff):.3g} (tolerance 1e-6: {"equal" if np.nanmax(diff) <= 1e-6 else "DIFFERENT"})')
PY
echo "run directories: $out/distributed (the ROS run) and $out/simulated"
