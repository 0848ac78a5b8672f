#!/usr/bin/env bash
# The test command (README, .ci/run): set up, package the FMUs, run every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release -p harness
cargo run --release -q -p harness -- package
cargo test --release --workspace --no-fail-fast -- --test-threads 2
