#!/usr/bin/env bash
# The main job: the paper's 30-agent manipulator scenario, centralized simulation of the
# sampled contract (10 ms control period, adaptive gain, the mapping), then the same
# schedule without the mapping, and the figures of both runs.
#   scripts/run_demo.sh [--seed N] [--out DIR]
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
seed=1
out="$repo/runs/demo"
while [ $# -gt 0 ]; do
  case "$1" in
    --seed) seed=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    -h|--help) sed -n 2,6p "$0"; exit 0 ;;
    *) echo "run_demo.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
bash "$repo/scripts/setup_env.sh"
mas="$repo/.venv/bin/mas-sync"
"$mas" design paper_manipulators_30
"$mas" simulate paper_manipulators_30 --seed "$seed" --out "$out/ntm"
"$mas" simulate paper_manipulators_30 --seed "$seed" --set protocol=plain \
  --schedule "$out/ntm/links.json" --out "$out/plain"
echo "run directories: $out/ntm and $out/plain (summary.json, trace.csv, links.json)"
