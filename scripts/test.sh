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
lints() {
    cargo fmt --check
    cargo clippy --all-targets -- -D warnings
    cargo clippy --features python --lib -- -D warnings
    ruff check python tests training benchmarks scripts
}
phase "formatting and lints (cargo fmt, clippy with and without the binding, ruff)" lints
phase "Rust tests (the physics core, no Python)" cargo test
# the spinning helpers' handshake under the loom model checker (its own build)
phase "model check of the thread handshake (loom)" \
    env RUSTFLAGS="--cfg loom" CARGO_TARGET_DIR=target/loom cargo test --release --lib loom
pytest_counted() {
    python -m pytest | tee target/pytest.log
    record "$(grep -oE '[0-9]+ passed' target/pytest.log | tail -1 | cut -d' ' -f1)" tests "passed (pytest)"
}
phase "Python tests" pytest_counted
