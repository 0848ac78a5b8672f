#!/usr/bin/env bash
# The test command (README, .ci/run): set up, package the FMUs, run every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# The FMU libraries are built in release (what users get); `package` runs that build.
cargo run --profile ci -q -p harness -- package
cargo test --profile ci --workspace --no-fail-fast -- --test-threads 2
