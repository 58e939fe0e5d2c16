#!/usr/bin/env bash
# The project's test command (README). Every layer: host crates, no_std build for the M3.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --release --locked
cargo build -p qekf-core -p qekf-driver --target thumbv7m-none-eabi --release --locked
# The Cortex-M3 firmware under QEMU (mps2-an385): the vendored trace through the packet protocol
# into the fixed-point EKF; its state lines must equal the host's (tests/firmware_filter.rs).
log="${CARGO_TARGET_DIR:-target}/firmware-qemu.log"
mkdir -p "$(dirname "$log")"
bash sim/qemu/run-firmware.sh > "$log"
grep -E '^instr step|^filter:|^result:|^check:' "$log"
# One full place-and-route of the default coprocessor (W = 26) on ECP5-45F: resources and Fmax.
cargo run --release --locked --quiet -- synth --target ecp5-45f --word-bits 26
