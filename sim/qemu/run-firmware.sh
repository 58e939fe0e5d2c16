#!/usr/bin/env bash
# Builds the Cortex-M3 firmware (firmware/, release), runs it on QEMU's mps2-an385 and prints
# its semihosting output; then compares the firmware's fixed-point filter with the host's: every
# `state,` line it printed must equal, byte for byte and in order, the line the same no_std code
# (qekf_core::filter) computes on the host (tests/firmware_filter.rs, test
# `firmware_expected_lines`, which writes them to $QEKF_FIRMWARE_EXPECTED). The verdict is the
# last line of stdout: `check: ok ...` or `check: FAIL ...`.
#
# Exit code: 0 = the trace decoded exactly, the filter ran and its states equal the host's;
# 1 = an error or a panic in the firmware; 3 = the host test failed or a state line differs
# (a diff of the first differences goes to stderr); 124 = timeout; 127 = no qemu.
#
# Environment:
#   ICOUNT_SHIFT   QEMU -icount shift (default 7: exact instruction counts; see
#                  firmware/src/icount.rs: at shift=0 SysTick ticks once per 40 instructions)
#   QEMU_TIMEOUT   seconds before the run is killed (default 120)
#   NO_BUILD=1     run the existing ELF without building
#   COMPARE=0      skip the comparison with the host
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

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

set +e
timeout "$timeout_s" qemu-system-arm \
    -M mps2-an385 -cpu cortex-m3 -nographic -monitor none -serial none \
    -semihosting-config enable=on,target=native \
    -icount shift="$icount_shift" \
    -kernel "$elf" </dev/null | tee "$work/firmware.log"
rc=${PIPESTATUS[0]}
set -e
if [ "$rc" -eq 124 ]; then
    echo "run-firmware: timed out after ${timeout_s}s" >&2
fi
if [ "$rc" -ne 0 ] || [ "${COMPARE:-1}" = 0 ]; then
    exit "$rc"
fi

# The host's lines: the same no_std filter on x86, the same inputs and plan.
if ! (cd "$root" && QEKF_FIRMWARE_EXPECTED="$work/expected.txt" \
        cargo test --release --locked --quiet --test firmware_filter -- --exact firmware_expected_lines >&2); then
    echo "check: FAIL (the host test firmware_expected_lines failed)"
    exit 3
fi
grep '^state,' "$work/firmware.log" > "$work/firmware.txt" || true
expected=$(wc -l < "$work/expected.txt")
got=$(wc -l < "$work/firmware.txt")
if [ "$expected" -gt 0 ] && diff -u "$work/expected.txt" "$work/firmware.txt" > "$work/diff.txt"; then
    echo "check: ok (all $got state lines of the firmware equal the host's, tests/firmware_filter.rs)"
    exit 0
fi
differing=$(grep -c '^-state,' "$work/diff.txt" || true)
echo "check: FAIL ($differing of $expected host state lines differ or are missing; the firmware printed $got)"
head -n 40 "$work/diff.txt" >&2
exit 3
