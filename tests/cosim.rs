//! The firmware in the loop (`qekf::cosim`): the Cortex-M3 firmware under QEMU drives the
//! RustHDL coprocessor over the semihosting bridge, and its states are byte for byte those of
//! the deployed filter run on the host (`qekf::m3`, what `replay --host m3` writes), on a
//! trace with outliers so that the gate's exclusions go over the bridge too. The all-software
//! firmware gives the same bytes. (scripts/test.sh runs the whole vendored trace through
//! `qekf cosim --engine verilator --lanes 4`.)

#[path = "common/outliers.rs"]
#[allow(dead_code)]
mod outliers;

use qekf::cosim::{self, CosimConfig, CosimEngine};
use qekf::m3::{self, M3Options};
use qekf::qmodel::plan::DEFAULT_MARGIN_BITS;
use qekf::qmodel::Ranges;
use qekf::setup::Setup;
use qekf_core::qformat::Rounding;

/// Steps of the shortened outlier trace (its outliers are at steps 4, 6 and 9).
const SAMPLES: usize = 16;

fn states_bytes(rows: &[qekf::ekf::StateRow]) -> Vec<u8> {
    let mut v = Vec::new();
    qekf::output::write_states(&mut v, rows).unwrap();
    v
}

fn run(engine: CosimEngine, dir: &std::path::Path) -> (qekf::cosim::CosimResult, Vec<u8>) {
    let setup = Setup::vendored().unwrap();
    let mut trace = outliers::outlier_trace();
    trace.samples.truncate(SAMPLES);
    let trace_path = dir.join("trace.csv");
    qekf::simulate::write_trace(&trace, std::fs::File::create(&trace_path).unwrap()).unwrap();
    let trace = qekf::trace::Trace::load(&trace_path).unwrap();
    let plan = Ranges::shipped().unwrap().plan(26, Rounding::Nearest, DEFAULT_MARGIN_BITS).unwrap();
    let host = m3::run(&setup, &trace, plan.words(), &M3Options::firmware(&setup), qekf_core::filter::Software, |_| {}).unwrap();
    assert!(host.stats.gate.total() >= 2, "the outliers are rejected on the host: {:?}", host.stats.gate);
    let cfg = CosimConfig {
        engine,
        lanes: 1,
        setup: setup.source.clone(),
        trace: trace_path,
        plan,
        verilator_seed: 1,
        timeout_s: 900,
        gate: true,
        bridge_log: None,
    };
    let work = dir.join(format!("{engine:?}"));
    std::fs::create_dir_all(&work).unwrap();
    let r = cosim::cosim(&cfg, &work, |_| {}).unwrap();
    assert_eq!(r.gate, host.stats.gate, "the firmware's gate decided as the host's");
    (r, states_bytes(&host.rows))
}

#[test]
fn firmware_drives_the_rtl_coprocessor_bit_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let (r, host) = run(CosimEngine::Rtl, dir.path());
    assert_eq!(r.rows.len(), SAMPLES);
    assert!(states_bytes(&r.rows) == host, "the cosimulated states differ from replay --host m3's");
    assert_eq!(r.steps.len(), SAMPLES - 1);
    for s in &r.steps {
        // The timeline's identity, and a coprocessor that ran: a whole step's CYCLES.
        assert_eq!(s.cycles, s.instr + s.bus + s.wait, "k = {}", s.k);
        assert_eq!(s.rows, 14);
        assert!(s.coproc > 10_000 && s.bus > 0 && s.transfers > 200, "k = {}: {s:?}", s.k);
        // The prediction overlaps the host share: the M3 waits less than the coprocessor runs.
        assert!(s.wait < s.coproc, "k = {}: {s:?}", s.k);
    }
    assert!(r.bridge_overhead > 0);
    assert!(cosim::end_to_end_line(&r.steps).starts_with("end-to-end: mean "));
}

#[test]
fn the_software_firmware_gives_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (r, host) = run(CosimEngine::Software, dir.path());
    assert!(states_bytes(&r.rows) == host, "the all-software firmware's states differ from replay --host m3's");
    for s in &r.steps {
        assert_eq!((s.cycles, s.bus, s.wait, s.coproc), (s.instr, 0, 0, 0));
        // The hot spots ran on the M3: at least one instruction per MAC (14,222) beyond the
        // host share and the scaling, which the firmware counted.
        assert!(s.host > 0 && s.scaling > 0 && s.instr > s.host + s.scaling + 14_222, "k = {}: {s:?}", s.k);
    }
}
