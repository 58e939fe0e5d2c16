#!/usr/bin/env bash
# The project's test command (README). Every layer: host crates, no_std build for the M3.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --release --locked
cargo build -p qekf-core -p qekf-driver --target thumbv7m-none-eabi --release --locked
# The Cortex-M3 firmware under QEMU (mps2-an385): decodes the vendored trace from the sensor
# packet protocol and checks every value; exits non-zero on any mismatch.
bash sim/qemu/run-firmware.sh > target/firmware-qemu.log
tail -n 4 target/firmware-qemu.log
