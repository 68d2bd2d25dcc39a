#!/usr/bin/env bash
# The input fuzzer (test/unit/test_fuzz.py) with a larger budget than CI's, and its statistics
# (what share of the inputs ran, and which key refused the others).
#   scripts/fuzz.sh [EXAMPLES_PER_PROPERTY]      # default 2000
set -euo pipefail
repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
FUZZ_EXAMPLES=${1:-2000} exec bash "$repo/scripts/run_tests.sh" test/unit/test_fuzz.py \
  --hypothesis-show-statistics
