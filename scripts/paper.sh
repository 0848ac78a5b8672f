#!/usr/bin/env bash
# The main job (README): install the build dependencies when missing, build the FMUs and run the paper's
# experiments with no hardware. Extra arguments go to `harness paper` (e.g. --out DIR, --quick).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --build-only
cargo run --release -p harness -- paper "$@"
