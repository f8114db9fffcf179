#!/usr/bin/env bash
# The Python bindings' test suite (crates/python, package kestrel-gym): builds and installs
# the package into a venv with pip (maturin from PyPI), installs gymnasium, numpy, pytest,
# torch, stable-baselines3 and safetensors, and runs the pytest suite, which checks every
# registered env with gymnasium's env checker and the classic envs against gymnasium's own,
# trains Stable-Baselines3 for a few hundred steps, and flies `kestrel eval`'s episodes with
# kestrel_gym.torch_policy; then the Rust core's own tests (`cargo test` in crates/python,
# outside the workspace, needs no Python).
#
# torch from PyPI brings the NVIDIA CUDA wheels: about 3.1 GB downloaded, 5.7 GB in the
# venv, about 90 s cold at 40 MB/s (2026-12-25); warm runs reuse the venv. With
# KESTREL_PY_NO_TORCH=1 it skips torch, SB3 and safetensors (their tests then skip).
#
#   scripts/python-ci.sh            # venv in target/pyvenv (kept: warm runs reuse it)
#
# Environment: PYTHON (default python3), KESTREL_PY_VENV (the venv's folder),
# CARGO_BUILD_JOBS (default 2), KESTREL_BIN (the CLI release build the torch_policy and
# registry tests run; default target/release/kestrel), KESTREL_PY_NO_TORCH. Without a python3 that can make a venv it prints
# "python tests SKIPPED: ..." and exits 0, so that a Rust-only machine is unaffected.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
py="${PYTHON:-python3}"

if ! command -v "$py" >/dev/null 2>&1; then
    echo "python tests SKIPPED: no $py on PATH"
    exit 0
fi
if ! "$py" -c 'import sys, venv, ensurepip; sys.exit(sys.version_info < (3, 9))' >/dev/null 2>&1; then
    echo "python tests SKIPPED: $py is older than 3.9 or lacks venv/ensurepip"
    exit 0
fi

venv="${KESTREL_PY_VENV:-$root/target/pyvenv}"
start=$(date +%s)
if [ ! -x "$venv/bin/python" ]; then
    mkdir -p "$(dirname "$venv")"
    if ! "$py" -m venv "$venv"; then
        rm -rf "$venv"
        echo "python tests SKIPPED: $py -m venv failed"
        exit 0
    fi
fi
export CARGO_BUILD_JOBS="${CARGO_BUILD_JOBS:-2}"
export PIP_DISABLE_PIP_VERSION_CHECK=1

echo "python-ci: installing gymnasium, numpy, pytest and kestrel-gym into $venv"
"$venv/bin/python" -m pip install --quiet gymnasium numpy pytest
if [ "${KESTREL_PY_NO_TORCH:-0}" != 1 ]; then
    t0=$(date +%s)
    "$venv/bin/python" -m pip install --quiet torch stable-baselines3 safetensors
    echo "python-ci: torch, stable-baselines3 and safetensors in $(( $(date +%s) - t0 )) s"
fi
# --force-reinstall of our package only: the version does not change between commits.
"$venv/bin/python" -m pip install --quiet --force-reinstall --no-deps "$root/crates/python"
echo "python-ci: installed in $(( $(date +%s) - start )) s"

# The CLI-registry test compares with `kestrel list` when a release build is at hand.
cd "$root/crates/python"
"$venv/bin/python" -m pytest -q -p no:cacheprovider tests
# The Rust core's own tests (no Python needed), reusing the dependencies the wheel built.
echo "python-ci: cargo test of the Rust core"
cargo test --release --quiet
echo "python-ci: done in $(( $(date +%s) - start )) s"
