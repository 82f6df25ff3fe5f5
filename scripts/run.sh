#!/usr/bin/env bash
# The README's main job: set up, then fly the paper's digital-8 in the three configurations
# (and the variants that measure every change from the paper) and write the results to out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
mkdir -p out
exec .venv/bin/vamex-results --out out/results.md --json out/results.json "$@"
