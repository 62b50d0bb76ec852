#!/usr/bin/env bash
# Sets up everything the tests need on a fresh machine (a virtualenv in .venv,
# the Python test dependencies from PyPI, the Rust extension built by maturin)
# and runs all the checks and tests: formatting, lints, `cargo test`, pytest.
# Any failure, and pytest finding no tests (exit code 5), fails the script.
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== setup"
python3 -m venv .venv
# shellcheck disable=SC1091
. .venv/bin/activate
python -m pip install -q --upgrade pip
# the ray extra too: tests/python/test_ray.py fails (it does not skip) without Ray
python -m pip install -q -e ".[test,ray]"

echo "== formatting and lints"
cargo fmt --check
cargo clippy --all-targets -- -D warnings
cargo clippy --features python --lib -- -D warnings
ruff check python tests training benchmarks

echo "== Rust tests (the physics core, no Python)"
cargo test

echo "== Python tests"
python -m pytest
