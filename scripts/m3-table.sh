#!/usr/bin/env bash
# The README's measured M3 table: `qekf cosim` on the vendored trace with the hot spots in
# software and on the Verilated coprocessor at L = 1, 4 and 8 (W = 26, gate on), and the mean
# of each part over the 14-row steps, as Markdown rows. Each run prints its `end-to-end:` line
# to stderr. Takes a few minutes (the firmware is built twice, the coprocessor three times).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${CARGO_TARGET_DIR:-target}/m3-table"
mkdir -p "$out"
cargo build --release --locked --quiet
echo "| hot spots | host share | scaling | gate decision | driver, hot spots on the M3 | instruction counting | host share + scaling + driver | bus cycles (transfers) | waiting | coprocessor clocks | **cycles per step** | at 25 MHz |"
echo "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
for cfg in "software 1" "verilator 1" "verilator 4" "verilator 8"; do
    set -- $cfg
    engine=$1 lanes=$2
    csv="$out/steps-$engine-l$lanes.csv"
    ./target/release/qekf cosim --engine "$engine" --lanes "$lanes" --word-bits 26 --steps-csv "$csv" 2>&1 | grep '^end-to-end:' >&2
    name=$([ "$engine" = software ] && echo "software (M3 only)" || echo "coprocessor, L = $lanes")
    # k,rows,cycles,m3_instructions,host,scaling,gate,driver,bus_cycles,wait_cycles,coprocessor_clocks,transfers,metering
    awk -F, -v name="$name" -v sw="$([ "$engine" = software ] && echo 1 || echo 0)" '
        NR > 1 && $2 == 14 { n++; for (i = 3; i <= 13; i++) s[i] += $i }
        function k(v) { return v >= 1e6 ? sprintf("%.3f M", v / 1e6) : sprintf("%.1f k", v / 1e3) }
        END {
            if (n == 0) { print "no 14-row step" > "/dev/stderr"; exit 1 }
            for (i = 3; i <= 13; i++) m[i] = s[i] / n
            gate = sw ? "(in the next column)" : k(m[7])
            counting = sw ? "-" : k(m[13])
            share = sw ? "-" : sprintf("%.0f", m[5] + m[6] + m[8])
            bus = sw ? "-" : sprintf("%.0f (%.0f)", m[9], m[12])
            wait = sw ? "-" : sprintf("%.0f", m[10])
            cop = sw ? "-" : sprintf("%.0f", m[11])
            printf "| %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | **%s** | %.2f ms |\n", name, k(m[5]), k(m[6]), gate, k(m[8]), counting, share, bus, wait, cop, k(m[3]), m[3] / 25e3
        }' "$csv"
done
