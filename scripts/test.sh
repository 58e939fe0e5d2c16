#!/usr/bin/env bash
# The project's test command (README). Every layer: host crates, no_std build for the M3. It
# installs what is missing first (scripts/install-tools.sh), so it runs on a fresh machine.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-tools.sh
# Verilator is required (the differential tests, the lint, the verilator replay): no silent pass.
for t in verilator g++ make; do
  if ! command -v "$t" >/dev/null; then
    echo "$t not found: install it with \`apt-get install -y --no-install-recommends verilator g++ make\` (scripts/install-tools.sh does, as root)" >&2
    exit 1
  fi
done
# The committed hdl/ as it is, every top with its hierarchy: `verilator --lint-only -Wall`, no
# waiver (the tests lint what the generators make; tests/codegen.rs checks hdl/ is that).
(
  cd hdl
  verilator --lint-only -Wall --top-module qekf_coproc_w26 qekf_coproc_w26*.v
  for top in qekf_mac_w24 qekf_sqrt_w24 qekf_recip_w24; do
    verilator --lint-only -Wall --top-module "$top" "$top"*.v
  done
)
echo "lint: hdl/ clean"
# The Rust style (rustfmt.toml; the firmware is a crate of its own). Generated Rust is kept as
# its generator writes it (`#[rustfmt::skip]` where a test includes it).
cargo fmt --all --check
(cd firmware && cargo fmt --check)
echo "fmt: clean"
cargo test --workspace --release --locked
cargo build -p qekf-core -p qekf-driver --target thumbv7m-none-eabi --release --locked
# The API docs build without a warning (broken intra-doc links, unescaped brackets).
RUSTDOCFLAGS="-D warnings" cargo doc --no-deps --workspace --locked --quiet
echo "doc: no warnings"
# The Cortex-M3 firmware under QEMU (mps2-an385): the vendored trace through the packet protocol
# into the fixed-point EKF; its state lines must equal the host's (tests/firmware_filter.rs).
log="${CARGO_TARGET_DIR:-target}/firmware-qemu.log"
mkdir -p "$(dirname "$log")"
bash sim/qemu/run-firmware.sh > "$log"
grep -E '^instr step|^filter:|^result:|^check:' "$log"
# The whole vendored trace through the M3 driver and the RustHDL coprocessor, clock by clock,
# at 1, 4 and 8 MAC lanes: its states CSV must equal the bit-exact model's byte for byte. The
# same through the Verilated Verilog (random power-up values): byte-identical states, and the
# same cycle figures as the RustHDL simulator (predict/update CYCLES, bus clocks, transfers, and
# a digest of every command's CYCLES, bus clocks and polls). The replay summary goes to stderr
# with --out, hence 2>&1. The innovation gate is on (the default): every step pauses for it.
out="${CARGO_TARGET_DIR:-target}"
# The firmware in the loop: the M3 firmware under QEMU drives the Verilated coprocessor (L = 4)
# over the semihosting bridge; its states are byte-identical to the host's prediction of the
# deployed system (`replay --host m3`).
cargo run --release --locked --quiet -- replay --engine fixed --host m3 --word-bits 26 --out "$out/states-m3.csv"
cargo run --release --locked --quiet -- cosim --engine verilator --word-bits 26 --lanes 4 --out "$out/states-cosim-l4.csv" --steps-csv "$out/cosim-l4-steps.csv"
cmp "$out/states-cosim-l4.csv" "$out/states-m3.csv"
echo "cosim, verilator, L = 4: byte-identical to replay --engine fixed --host m3"
cargo run --release --locked --quiet -- replay --engine fixed --word-bits 26 --out "$out/states-fixed.csv"
cycles() { sed -n 's/^\(rtl\|verilator\) coprocessor: \(.*\); simulated at .*/\2/p' "$1"; }
for lanes in 1 4 8; do
  for engine in rtl verilator; do
    cargo run --release --locked --quiet -- replay --engine $engine --word-bits 26 --lanes $lanes --out "$out/states-$engine-l$lanes.csv" 2>&1 | tee "$out/replay-$engine-l$lanes.txt"
    cmp "$out/states-$engine-l$lanes.csv" "$out/states-fixed.csv"
    echo "$engine replay, L = $lanes: byte-identical to the fixed-point model"
  done
  a="$out/replay-rtl-l$lanes.txt" b="$out/replay-verilator-l$lanes.txt"
  if [ -z "$(cycles "$a")" ] || [ "$(cycles "$a")" != "$(cycles "$b")" ]; then
    echo "cycle figures differ between the rtl and verilator replays at L = $lanes:" >&2
    diff <(cycles "$a") <(cycles "$b") >&2 || true
    exit 1
  fi
  echo "verilator replay, L = $lanes: cycle figures equal to the rtl replay's"
done
# Place and route the default coprocessor (W = 26) on the ECP5-25F, and the four-lane one on
# the ECP5-25F, whose block RAMs hold it since the term generator (49 of 56; ~15-45 min on 2
# cores, 5-31 of them nextpnr's router): resources and Fmax (a failure to place is an error). The 45F
# (the same L = 1 design on a larger part, ~6 min) is left to the README's command: the 25F is
# the part that has to hold it, and the CI run was 73 min of its 90.
cargo run --release --locked --quiet -- synth --target ecp5-25f --word-bits 26
cargo run --release --locked --quiet -- synth --target ecp5-25f --word-bits 26 --lanes 4
