#!/usr/bin/env bash
# Runs every test of the project: the README's test command, and what CI runs (.ci/run).
# Installs what it needs itself (rustup components and targets).
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n==> %s\n' "$*"; }

step "toolchain"
rustup component add rustfmt clippy >/dev/null 2>&1 || true
rustup target add thumbv7em-none-eabihf

step "format"
cargo fmt --all -- --check

step "clippy"
cargo clippy --workspace --all-targets -- -D warnings

step "tests"
cargo test --workspace

step "docs"
RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps

step "no_std core for thumbv7em-none-eabihf (imm-core alone)"
cargo build -p imm-core --release --target thumbv7em-none-eabihf

step "C ABI: the committed header matches the code; the C firmware under QEMU (static library for thumbv7em-none-eabihf, RMSE vs the Rust firmware, budgets)"
bash scripts/c_header_check.sh
bash scripts/firmware_c.sh

step "drive firmware under QEMU (Cortex-M4F, f32): RMSE vs host, instruction and size budgets"
bash scripts/firmware.sh

step "Python package: fresh venv, pip install ./bindings/python, pytest, mypy, examples"
bash scripts/python_tests.sh

step "MCAP logs read by the official Python mcap package (same venv): finished, aborted, killed and recovered"
cargo build --release -p imm-sim --bin imm-sim --example write_test_log
release_dir="${CARGO_TARGET_DIR:-$(pwd)/target}/release"
IMM_WRITE_TEST_LOG="$release_dir/examples/write_test_log" \
IMM_SIM="$release_dir/imm-sim" \
    target/py-venv/bin/python -m pytest -W error -q tests/python

step "the paper run (the README's main command)"
cargo run --release -p imm-sim -- paper --out target/paper

step "the robustness report (the paper's design, robust_lqr and robust)"
cargo run --release -p imm-sim -- robustness

echo
echo "all checks passed"
