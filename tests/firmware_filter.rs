//! The whole filter in fixed point (`qekf_core::filter`, `no_std`: what the Cortex-M3 firmware
//! runs) on the host, over the vendored trace, with the firmware's inputs (the trace quantised
//! to the sensor packets' counts and pixels, as `firmware/build.rs` encodes them) and the
//! firmware's plan (`firmware/src/plan_generated.rs`, checked up to date here).
//!
//! It is compared with the root crate's `--engine fixed` replay at the same plan (f64 host
//! share, the same bit-exact hot spots) and with the f64 filter. The comparison lines the
//! firmware prints under QEMU are the ones [`firmware_expected_lines`] computes;
//! `sim/qemu/run-firmware.sh` runs that test with `QEKF_FIRMWARE_EXPECTED=<file>` and diffs.

use qekf::ekf::filter::pose_deviation;
use qekf::ekf::model::{idx, StateVec};
use qekf::ekf::{LossPolicy, Replay, Variant};
use qekf::qmodel::plan::DEFAULT_MARGIN_BITS;
use qekf::qmodel::{Ranges, ScalingPlan, UpdateForm};
use qekf::setup::Setup;
use qekf::sweep::{self, SweepConfig};
use qekf::trace::Trace;
use qekf::N_STATE;
use qekf::m3::{self, M3Options, M3Run};
use qekf_core::filter;
use qekf_core::host::{self, State};
use qekf_core::qformat::Rounding;

#[path = "../firmware/src/plan_generated.rs"]
mod plan_generated;

/// The firmware's plan file, relative to the repository root.
const PLAN_FILE: &str = "firmware/src/plan_generated.rs";
/// The firmware's word length: the smallest within 0.1 mm / 0.01 deg of f64 per `qekf sweep`.
const WORD_BITS: u32 = 26;

/// Largest deviation over the 255 states of the vendored trace, measured, and the bounds
/// asserted (about 1.5x the measurement; against f64, the sweep's target):
///
/// | W | against | measured | bound |
/// | --- | --- | --- | --- |
/// | 26 | the f64 filter | 0.0533 mm, 0.00684 deg | 0.1 mm, 0.01 deg |
/// | 26 | `--engine fixed` (f64 host share, same hot spots) | 0.0770 mm, 0.0117 deg | 0.12 mm, 0.018 deg |
/// | 48 | `--engine fixed` | 1.20e-4 mm, 3.45e-5 deg | 2.5e-4 mm, 7e-5 deg |
///
/// At W = 26 the two fixed-point filters are as far from each other as each is from f64 (the
/// `--engine fixed` replay: 0.0526 mm, 0.0060 deg): the 26-bit hot spots' rounding noise
/// dominates, and a perturbation as small as the 32-bit host share's rounding gives it
/// another realisation. At W = 48 the hot spots are near-exact and what is left is the
/// host share's own floor (32-bit words; the camera geometry amplifies a 1e-5 px error in h
/// to ~1e-7 m), present from the first step and not growing: this checks the conversions
/// (A~, H~, nu~, R~, Q~, x + D dx~) and the input path.
const BOUND_F64: (f64, f64) = (0.1, 0.01);
const BOUND_FIXED: (f64, f64) = (0.12, 0.018);
const BOUND_FIXED_W48: (f64, f64) = (2.5e-4, 7e-5);

fn cfg() -> SweepConfig {
    SweepConfig { variant: Variant::Published, policy: LossPolicy::ReuseLast, form: UpdateForm::Symmetric, rounding: Rounding::Nearest, margin_bits: DEFAULT_MARGIN_BITS }
}

/// The plan as `qekf plan --word-bits W` derives it (the shipped ranges).
fn plan_at(_setup: &Setup, _trace: &Trace, word_bits: u32) -> ScalingPlan {
    Ranges::shipped().unwrap().plan(word_bits, Rounding::Nearest, DEFAULT_MARGIN_BITS).unwrap()
}

fn plan(setup: &Setup, trace: &Trace) -> ScalingPlan {
    plan_at(setup, trace, WORD_BITS)
}

/// The deployed filter's run (`qekf::m3`, what the firmware computes).
type Run = M3Run;

/// The no_std fixed filter over the trace, as the firmware runs it (with the firmware's plan).
fn run_fixed_filter(setup: &Setup, trace: &Trace) -> Run {
    run_with(setup, trace, plan_generated::PLAN)
}

fn run_with(setup: &Setup, trace: &Trace, plan: qekf_core::plan::PlanWords) -> Run {
    m3::run(setup, trace, plan, &M3Options::firmware(setup), qekf_core::filter::Software, |_| {}).unwrap()
}

fn real(x: &State) -> StateVec {
    StateVec::from_fn(|i, _| filter::state_value(x, i))
}

/// Largest position (mm) and attitude (deg) deviation of the run from a replay, row by row.
fn deviation(run: &Run, other: &Replay) -> (f64, f64) {
    assert_eq!(run.states.len(), other.rows.len());
    run.states.iter().zip(&other.rows).fold((0.0f64, 0.0f64), |(mp, ma), ((k, x), row)| {
        assert_eq!(*k, row.k);
        let (p, a) = pose_deviation(&real(x), &row.x);
        (mp.max(p), ma.max(a))
    })
}

#[test]
fn generated_plan_is_up_to_date() {
    let (setup, trace) = (Setup::vendored().unwrap(), Trace::vendored().unwrap());
    let plan = plan(&setup, &trace);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(PLAN_FILE);
    let committed = std::fs::read_to_string(&path).unwrap();
    assert!(
        committed == plan.emit_rust(),
        "{PLAN_FILE} is out of date: regenerate it with `cargo run --release -- plan --word-bits {WORD_BITS} --emit-rust {PLAN_FILE}`"
    );
    assert_eq!(plan_generated::PLAN, plan.words());
    plan_generated::PLAN.check().unwrap();
}

/// The firmware's W = 26 is sufficient on the vendored trace: `qekf sweep` names a smallest word
/// length from which on every longer one stays within 0.1 mm and 0.01 deg of f64 over the whole
/// trace, and it is at most 26 (25 with the shipped plan's extra state exponents; the held-out
/// set needs more: tests/validation.rs).
#[test]
fn firmware_word_length_is_sufficient() {
    let (setup, trace) = (Setup::vendored().unwrap(), Trace::vendored().unwrap());
    let ranges = Ranges::shipped().unwrap();
    let rows = sweep::sweep(&setup, &trace, &ranges, WORD_BITS - 3..=48, &cfg(), || {}).unwrap();
    let smallest = sweep::smallest_sufficient(&rows, sweep::TARGET_MM, sweep::TARGET_DEG).expect("some word length suffices");
    assert!(smallest <= WORD_BITS && smallest > WORD_BITS - 3, "smallest sufficient W on the vendored trace: {smallest}");
    assert_eq!(plan_generated::PLAN.word_bits, WORD_BITS);
}

#[test]
fn fixed_filter_tracks_the_fixed_engine_and_f64() {
    let (setup, trace) = (Setup::vendored().unwrap(), Trace::vendored().unwrap());
    let run = run_fixed_filter(&setup, &trace);
    assert_eq!(run.stats.steps, trace.len() - 1);
    assert_eq!((run.stats.cholesky_failures, run.stats.host_failures, run.saturations), (0, 0, 0));
    let f64_run = sweep::f64_replay(&setup, &trace, &cfg());
    let (fixed_run, fixed_stats) = sweep::fixed_replay(&setup, &trace, &plan(&setup, &trace), &cfg());
    assert_eq!((fixed_run.stats.failures, fixed_stats.total_saturations()), (0, 0));
    let (dp, da) = deviation(&run, &f64_run);
    let (fp, fa) = deviation(&run, &fixed_run);
    eprintln!("no_std fixed filter (W = {WORD_BITS}) vs f64: {dp:.4} mm, {da:.5} deg; vs --engine fixed: {fp:.4} mm, {fa:.5} deg");
    assert!(dp <= BOUND_F64.0 && da <= BOUND_F64.1, "vs f64: {dp} mm, {da} deg");
    assert!(fp <= BOUND_FIXED.0 && fa <= BOUND_FIXED.1, "vs --engine fixed: {fp} mm, {fa} deg");
    // Every state stays finite and sane: the bias states move by less than 0.1 from x0.
    let x0 = setup.filter.x0;
    for (k, x) in &run.states {
        let x = real(x);
        for i in idx::BG..N_STATE {
            assert!((x[i] - x0[i]).abs() < 0.1, "k = {k}: bias state {i} = {}", x[i]);
        }
    }
}

/// At W = 48 only the host share's floor separates the no_std filter from `--engine fixed`.
#[test]
fn fixed_filter_matches_the_fixed_engine_at_48_bits() {
    let (setup, trace) = (Setup::vendored().unwrap(), Trace::vendored().unwrap());
    let plan = plan_at(&setup, &trace, 48);
    let run = run_with(&setup, &trace, plan.words());
    assert_eq!((run.stats.cholesky_failures, run.stats.host_failures, run.saturations), (0, 0, 0));
    let (fixed_run, _) = sweep::fixed_replay(&setup, &trace, &plan, &cfg());
    let (fp, fa) = deviation(&run, &fixed_run);
    eprintln!("no_std fixed filter (W = 48) vs --engine fixed: {fp:.3e} mm, {fa:.3e} deg");
    assert!(fp <= BOUND_FIXED_W48.0 && fa <= BOUND_FIXED_W48.1, "vs --engine fixed at W = 48: {fp} mm, {fa} deg");
}

/// After every step q is a unit quaternion to the precision of its format (Q2.30): the
/// normalisation leaves | |q|^2 - 1 | within 4 ulps of Q2.30, i.e. | |q| - 1 | within 2
/// (measured: 2.37 ulps of |q|^2).
#[test]
fn quaternion_stays_unit() {
    let (setup, trace) = (Setup::vendored().unwrap(), Trace::vendored().unwrap());
    let run = run_fixed_filter(&setup, &trace);
    let one = 1i128 << (2 * host::QUAT.frac_bits);
    let ulp = 1i128 << host::QUAT.frac_bits; // 2^-30 in units of |q|^2 (2^-60)
    let worst = run.states[1..]
        .iter()
        .map(|(_, x)| ((0..4).map(|i| i128::from(x[i]) * i128::from(x[i])).sum::<i128>() - one).abs())
        .max()
        .unwrap();
    eprintln!("largest | |q|^2 - 1 | = {:.2} ulps of Q2.30", worst as f64 / ulp as f64);
    assert!(worst <= 4 * ulp, "| |q|^2 - 1 | = {worst} * 2^-60 > 4 ulps of Q2.30");
}

/// The comparison lines of the firmware (`state,k,...`, one per state): 255 of them, every
/// step updated with all 14 rows. With `QEKF_FIRMWARE_EXPECTED=<file>` they are written there
/// (`sim/qemu/run-firmware.sh` diffs them with the firmware's).
#[test]
fn firmware_expected_lines() {
    let (setup, trace) = (Setup::vendored().unwrap(), Trace::vendored().unwrap());
    let run = run_fixed_filter(&setup, &trace);
    assert_eq!(run.lines.len(), trace.len());
    assert!(run.lines[0].starts_with("state,0,init,"));
    for l in &run.lines[1..] {
        assert!(l.contains(",ok,14,f,f,"), "{l}");
        assert_eq!(l.split(',').count(), 6 + 2 * N_STATE, "{l}");
    }
    if let Some(path) = std::env::var_os("QEKF_FIRMWARE_EXPECTED") {
        let mut text = run.lines.join("\n");
        text.push('\n');
        std::fs::write(&path, text).unwrap_or_else(|e| panic!("cannot write {}: {e}", path.to_string_lossy()));
        eprintln!("wrote {} lines to {}", run.lines.len(), path.to_string_lossy());
    }
}


/// The innovation gate in the M3's filter: outliers (a marker 100 px off, two markers swapped,
/// a gyro spike of 1.5 rad/s, an accelerometer reading of 15 m/s^2, the largest the packets'
/// +-2 g range holds) are rejected and the run stays within 10 mm / 1 deg of the clean f64 run.
#[test]
fn fixed_filter_gates_outliers() {
    let (setup, trace) = (Setup::vendored().unwrap(), Trace::vendored().unwrap());
    let clean = sweep::f64_replay(&setup, &trace, &cfg());
    let edit = |f: &dyn Fn(&mut qekf::trace::Sample)| {
        let mut t = trace.clone();
        f(&mut t.samples[100]);
        t
    };
    let cases: [(&str, Trace); 4] = [
        ("marker 100 px off", edit(&|s| s.markers[0] = s.markers[0].map(|p| p + nalgebra::Vector2::new(100.0, 0.0)))),
        ("markers swapped", edit(&|s| s.markers.swap(0, 2))),
        ("gyro spike", edit(&|s| s.imu.as_mut().unwrap().gyro.y += 1.5)),
        ("acc spike", edit(&|s| s.imu.as_mut().unwrap().acc.x = 15.0)),
    ];
    for (name, t) in &cases {
        let run = run_fixed_filter(&setup, t);
        assert!(run.stats.gate.total() > 0, "{name}: nothing rejected");
        assert_eq!((run.stats.cholesky_failures, run.stats.host_failures), (0, 0), "{name}");
        let (dp, da) = deviation(&run, &clean);
        assert!(dp < 10.0 && da < 1.0, "{name}: {dp} mm, {da} deg from the clean f64 run");
    }
    // The clean trace: nothing rejected.
    assert_eq!(run_fixed_filter(&setup, &trace).stats.gate.total(), 0);
}
