#!/usr/bin/env bash
# Runs every test of mbilqr: the Rust tests of the workspace, then pytest against the built
# extension, then mypy's stubtest of mbilqr/_core.pyi. It installs what it needs into ./.venv
# from the project's own files (Cargo.lock, pyproject.toml).
set -euo pipefail
cd "$(dirname "$0")/.."

python3 -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"

# `mbilqr render` draws offscreen through MuJoCo's EGL backend (Mesa); its tests need libEGL.
if ! ldconfig -p | grep -q 'libEGL_mesa\.so\.0'; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        apt-get install -y -q --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri
    else
        echo "test.sh: the render tests need libEGL (Debian: libegl1 libegl-mesa0)" >&2
    fi
fi

# The property tests draw the same cases on every run unless PROPTEST_RNG_SEED is set.
PROPTEST_RNG_SEED="${PROPTEST_RNG_SEED:-20261212}" cargo test --workspace --release --locked
# pytest on both cores, one test file per worker at a time (so a file's module fixtures and
# caches are computed once); the tests that assert a wall-clock bound run alone afterwards.
.venv/bin/python -m pytest -q -n 2 --dist loadfile -m "not timed"
.venv/bin/python -m pytest -q -m timed
.venv/bin/python -m mypy.stubtest mbilqr._core --allowlist .ci/stubtest-allowlist.txt
