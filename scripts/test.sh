#!/usr/bin/env bash
# Sets up everything the tests need on a fresh machine (a virtualenv in .venv,
# the Python test dependencies from PyPI, the Rust extension built by maturin)
# and runs all the checks and tests: formatting, lints, `cargo test`, pytest.
# Any failure, and pytest finding no tests (exit code 5), fails the script.
# Each phase is announced and timed (scripts/common.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
# shellcheck source=scripts/common.sh
. scripts/common.sh

# the ray extra too: tests/python/test_ray.py fails (it does not skip) without Ray
setup "test,ray"
phase "formatting (cargo fmt)" cargo fmt --check
phase "lints (clippy)" cargo clippy --all-targets -- -D warnings
phase "lints (clippy, the Python binding)" cargo clippy --features python --lib -- -D warnings
phase "lints (ruff)" ruff check python tests training benchmarks
phase "Rust tests (the physics core, no Python)" cargo test
# the spinning helpers' handshake under the loom model checker (its own build)
phase "model check of the thread handshake (loom)" \
    env RUSTFLAGS="--cfg loom" CARGO_TARGET_DIR=target/loom cargo test --release --lib loom
phase "Python tests" python -m pytest
