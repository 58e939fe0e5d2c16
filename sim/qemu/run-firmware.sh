#!/usr/bin/env bash
# Builds the Cortex-M3 firmware (firmware/, release) and runs it on QEMU's mps2-an385.
# Prints the firmware's semihosting output and exits with its exit code (0 = all samples of
# trace.csv decoded exactly; 1 = an error or a panic; 124 = timeout; 127 = no qemu).
#
# Environment:
#   ICOUNT_SHIFT   QEMU -icount shift (default 7: exact instruction counts; see
#                  firmware/src/icount.rs: at shift=0 SysTick ticks once per 40 instructions)
#   QEMU_TIMEOUT   seconds before the run is killed (default 120)
#   NO_BUILD=1     run the existing ELF without building
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
fw="$root/firmware"
icount_shift="${ICOUNT_SHIFT:-7}"
timeout_s="${QEMU_TIMEOUT:-120}"

if ! command -v qemu-system-arm >/dev/null 2>&1; then
    echo "run-firmware: qemu-system-arm not found (apt-get install -y --no-install-recommends qemu-system-arm)" >&2
    exit 127
fi

if [ "${NO_BUILD:-0}" != 1 ]; then
    # Built from firmware/ so that firmware/.cargo/config.toml (target, linker script) applies.
    (cd "$fw" && cargo build --release --quiet)
fi
elf="${CARGO_TARGET_DIR:-$fw/target}/thumbv7m-none-eabi/release/qekf-firmware"
if [ ! -f "$elf" ]; then
    echo "run-firmware: no ELF at $elf" >&2
    exit 1
fi

set +e
timeout "$timeout_s" qemu-system-arm \
    -M mps2-an385 -cpu cortex-m3 -nographic -monitor none -serial none \
    -semihosting-config enable=on,target=native \
    -icount shift="$icount_shift" \
    -kernel "$elf" </dev/null
rc=$?
set -e
if [ "$rc" -eq 124 ]; then
    echo "run-firmware: timed out after ${timeout_s}s" >&2
fi
exit "$rc"
