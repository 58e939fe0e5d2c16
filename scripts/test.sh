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
# The whole vendored trace through the M3 driver and the RustHDL coprocessor, clock by clock:
# its states CSV must equal the bit-exact model's byte for byte.
out="${CARGO_TARGET_DIR:-target}"
cargo run --release --locked --quiet -- replay --engine rtl --word-bits 26 --out "$out/states-rtl.csv"
cargo run --release --locked --quiet -- replay --engine fixed --word-bits 26 --out "$out/states-fixed.csv"
cmp "$out/states-rtl.csv" "$out/states-fixed.csv"
echo "rtl replay: byte-identical to the fixed-point model"
# One full place-and-route of the default coprocessor (W = 26) on ECP5-45F: resources and Fmax.
cargo run --release --locked --quiet -- synth --target ecp5-45f --word-bits 26
