#!/usr/bin/env bash
# docs/results.md is the results.md that `harness paper` writes into its output directory: the two must
# agree above the run's timings (the one part that depends on the machine), or the committed page is stale.
# Usage: scripts/check-results.sh RUN_DIR (the --out of a default `harness paper` run).
set -euo pipefail
cd "$(dirname "$0")/.."
run="${1:?usage: scripts/check-results.sh RUN_DIR}/results.md"
test -s "$run" || { echo "check-results: $run is missing or empty" >&2; exit 1; }
above_timings() { sed '/^## Timings of this run$/,$d' "$1"; }
if ! diff -u --label docs/results.md --label "$run" <(above_timings docs/results.md) <(above_timings "$run") > "$run.diff"; then
  echo "check-results: docs/results.md is stale: it differs from what this run measured ($run.diff, first lines below)." >&2
  echo "check-results: regenerate it with: harness paper --docs docs/results.md [--bench BENCH.json]" >&2
  head -40 "$run.diff" >&2
  exit 1
fi
rm -f "$run.diff"
echo "check-results: docs/results.md matches the run above its timings"
