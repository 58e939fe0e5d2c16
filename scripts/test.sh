#!/usr/bin/env bash
# The project's test command (README). Every layer: host crates, no_std build for the M3.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --release --locked
cargo build -p qekf-core --target thumbv7m-none-eabi --release --locked
