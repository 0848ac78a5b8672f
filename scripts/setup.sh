#!/usr/bin/env bash
# Installs what the build and the tests need on a fresh Debian machine (idempotent):
#   - libclang (the `fmi` crate generates its FMI bindings with bindgen at build time), a C compiler;
#   - a local Python virtual environment .venv with fmpy (the reference importer the tests compare against);
#   - xmllint (libxml2-utils): the tests validate every XML file the project writes against the official
#     FMI 2.0 and SSP 1.0 schemas that fmpy ships (harness/tests/schemas.rs);
#   - Slurm and munge (slurm-wlm, munge): harness/tests/slurm.rs runs the documented job array on a private
#     single-node Slurm (scripts/slurm-test.sh).
# `--build-only` installs only what building needs (the main job: scripts/paper.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
build_only=false
[ "${1:-}" = "--build-only" ] && build_only=true

pkgs=(libclang-dev gcc)
$build_only || pkgs+=(python3-venv libxml2-utils slurm-wlm munge)
need_apt=()
for pkg in "${pkgs[@]}"; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${need_apt[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

$build_only && { echo "setup: ok (build dependencies)"; exit 0; }

if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c "import fmpy" 2>/dev/null; then
  echo "setup: creating .venv with fmpy"
  python3 -m venv .venv 2>/dev/null || { rm -rf .venv; python3 -m virtualenv .venv; }
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -r scripts/requirements.txt
fi
echo "setup: ok ($(.venv/bin/python -c 'import fmpy; print("fmpy", fmpy.__version__)'))"
