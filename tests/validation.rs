//! Validation on data the shipped plan has not seen: the held-out set `data/validation.toml`
//! (scenarios, noise/loss combinations and seeds that `data/envelope.toml` does not have), and
//! what happens past the envelope (an imu-only marker loss). The figures are in the README.

use qekf::ekf::{self, model::StateMat, CovForm, F64Published, Filter, LossPolicy, Variant};
use qekf::envelope::{EnvRun, Envelope, ENVELOPE, VALIDATION};
use qekf::qmodel::{plan::DEFAULT_MARGIN_BITS, F64Lean, FixedEngine, Ranges, UpdateForm};
use qekf::setup::Setup;
use qekf::simulate::{self, NoiseModel, NoiseSource, Scenario, SimConfig, Truth};
use qekf::sweep::{self, SetRun, SweepConfig, TARGET_DEG, TARGET_MM};
use qekf::trace::Trace;
use qekf_core::qformat::Rounding;

/// The smallest word length the README names for the held-out set under the shipped plan.
const VALIDATED_WORD_BITS: u32 = 26;

fn cfg() -> SweepConfig {
    SweepConfig {
        variant: Variant::Published,
        policy: LossPolicy::ReuseLast,
        form: UpdateForm::Symmetric,
        rounding: Rounding::Nearest,
        margin_bits: DEFAULT_MARGIN_BITS,
    }
}

fn held_out(setup: &Setup) -> Vec<EnvRun> {
    Envelope::load(VALIDATION).unwrap().runs(setup, || {}).unwrap()
}

#[test]
fn the_validation_set_is_not_in_the_envelope() {
    let (env, val) = (Envelope::load(ENVELOPE).unwrap(), Envelope::load(VALIDATION).unwrap());
    for v in &val.runs {
        assert!(!env.runs.iter().any(|e| e.source == v.source && e.policy == v.policy && e.outliers == v.outliers), "{} is in the envelope", v.label);
    }
    // It has both policies, marker loss, a long run and the noise of Tables 6 and 8.
    assert!(val.runs.iter().any(|r| r.policy == LossPolicy::ImuOnly) && val.runs.iter().any(|r| r.policy == LossPolicy::ReuseLast));
    let sim = |f: &dyn Fn(&Scenario, &NoiseSource) -> bool| {
        val.runs.iter().any(|r| matches!(&r.source, qekf::envelope::Source::Simulated { scenario, noise, .. } if f(scenario, noise)))
    };
    assert!(sim(&|s, _| *s == Scenario::MarkerLoss) && sim(&|s, _| *s == Scenario::Long));
    assert!(sim(&|_, n| *n == NoiseSource::Table6) && sim(&|_, n| *n == NoiseSource::Table8));
}

/// The sweep on the held-out set under the shipped plan: the smallest sufficient word length is
/// the README's, with no saturation, Cholesky failure or out-of-envelope step from it on.
#[test]
fn held_out_set_smallest_sufficient_word_length() {
    let setup = Setup::vendored().unwrap();
    let runs = held_out(&setup);
    let set: Vec<SetRun> = runs.iter().map(|r| SetRun { label: &r.spec.label, trace: &r.trace, policy: r.spec.policy }).collect();
    let ranges = Ranges::shipped().unwrap();
    let (rows, _) = sweep::sweep_set(&setup, &set, &ranges, VALIDATED_WORD_BITS - 2..=32, &cfg(), || {}).unwrap();
    for r in &rows {
        eprintln!(
            "W = {}: {:.3e} mm, {:.3e} deg, sat {}, chol {}, out of envelope {}",
            r.word_bits, r.errors.max_pos_mm, r.errors.max_att_deg, r.saturations, r.cholesky_failures, r.out_of_envelope
        );
        assert_eq!(r.runs, runs.len());
    }
    assert_eq!(
        sweep::smallest_sufficient(&rows, TARGET_MM, TARGET_DEG),
        Some(VALIDATED_WORD_BITS),
        "update the README's held-out table and VALIDATED_WORD_BITS"
    );
    for r in rows.iter().filter(|r| r.word_bits >= VALIDATED_WORD_BITS) {
        assert_eq!((r.saturations, r.cholesky_failures, r.out_of_envelope), (0, 0, 0), "W = {}", r.word_bits);
    }
}

/// The imu-only marker loss of Exp. 2 (seed 7, held out) leaves the envelope (an imu-only marker
/// loss is past it at any W): the fixed engine flags the steps, never saturates or fails, and
/// is back within 0.1 mm / 0.01 deg of f64 once the markers return.
#[test]
fn imu_only_marker_loss_is_flagged_and_recovers_in_fixed_point() {
    let setup = Setup::vendored().unwrap();
    let truth = Truth::load(simulate::vendored_truth(2)).unwrap();
    let cfg_sim = SimConfig { losses: Scenario::MarkerLoss.loss_windows(), noise: NoiseModel::from_setup(&setup), ..SimConfig::new(&setup, 7) };
    let trace = simulate::simulate(&setup, &truth, &cfg_sim).unwrap().trace;
    let ranges = Ranges::shipped().unwrap();
    let lean = ekf::replay(
        &mut Filter::new(setup.clone(), Variant::Published, LossPolicy::ImuOnly, F64Lean::f64(ranges.scaling.clone(), UpdateForm::Symmetric)),
        &trace,
        |_| {},
    );
    for w in [26, 32] {
        let plan = ranges.plan(w, Rounding::Nearest, DEFAULT_MARGIN_BITS).unwrap();
        let mut f = Filter::new(setup.clone(), Variant::Published, LossPolicy::ImuOnly, FixedEngine::fixed(&plan, UpdateForm::Symmetric));
        let mut flagged = Vec::new();
        f.initialise(&trace.samples[0]);
        let mut rows = vec![f.x];
        for s in &trace.samples[1..] {
            let before = f.stats.out_of_envelope;
            f.step(s);
            if f.stats.out_of_envelope > before {
                flagged.push(s.k);
            }
            rows.push(f.x);
        }
        assert!(!flagged.is_empty(), "W = {w}: the loss was not flagged");
        // Flagged inside the losses only (n = 73..77, 85..115, 185..215), and the markers held.
        for &k in &flagged {
            assert!(simulate::MARKER_LOSS_WINDOWS.iter().any(|win| win.contains(k)), "W = {w}: step {k} flagged outside a loss");
        }
        assert!(f.stats.camera_reused > 0, "W = {w}: past the envelope the last marker set is held");
        assert_eq!((f.stats.failures, f.engine.arith.stats.total_saturations()), (0, 0), "W = {w}");
        // Recovered: 25 samples after the last loss on, within the target of the f64 run.
        let (mut dp, mut da) = (0.0f64, 0.0f64);
        for (x, r) in rows.iter().zip(&lean.rows).filter(|(_, r)| r.k >= 240) {
            let (p, a) = ekf::filter::pose_deviation(x, &r.x);
            dp = dp.max(p);
            da = da.max(a);
        }
        eprintln!("W = {w}: {} flagged steps ({flagged:?}); after k = 240: {dp:.3e} mm, {da:.3e} deg", flagged.len());
        assert!(dp <= TARGET_MM && da <= TARGET_DEG, "W = {w}: {dp} mm, {da} deg after the loss");
    }
}

/// Why f64-lean and f64 differ under imu-only marker loss (issue #12): 30 samples without the
/// camera grow P_pp from ~5e-8 to ~28 m^2, and the first camera update shrinks it by 9 orders
/// of magnitude. The published update (I - K C) P loses those digits in f64 (P_px comes out
/// negative), the Cholesky / G G^T update of the lean program does not: it agrees with the
/// Joseph form, the published f64 does not.
#[test]
fn f64_published_update_loses_precision_after_an_imu_only_marker_loss() {
    let setup = Setup::vendored().unwrap();
    let truth = Truth::load(simulate::vendored_truth(2)).unwrap();
    let cfg_sim = SimConfig { losses: Scenario::MarkerLoss.loss_windows(), ..SimConfig::new(&setup, 1) };
    let trace: Trace = simulate::simulate(&setup, &truth, &cfg_sim).unwrap().trace;
    let run = |form: CovForm| {
        ekf::replay(
            &mut Filter::new(setup.clone(), Variant::Published, LossPolicy::ImuOnly, F64Published::with_form(&StateMat::zeros(), form)),
            &trace,
            |_| {},
        )
    };
    let (published, joseph) = (run(CovForm::Published), run(CovForm::Joseph));
    let lean = ekf::replay(
        &mut Filter::new(
            setup.clone(),
            Variant::Published,
            LossPolicy::ImuOnly,
            F64Lean::f64(qekf::qmodel::Scaling::identity(), UpdateForm::Symmetric),
        ),
        &trace,
        |_| {},
    );
    let at = |r: &ekf::Replay, k: i64| r.rows.iter().find(|row| row.k == k).unwrap().p_diag[10];
    assert!(at(&published, 114) > 1.0, "P_px before the markers return: {}", at(&published, 114));
    assert!(at(&published, 115) < 0.0, "the published update's P_px after the return: {}", at(&published, 115));
    assert!(at(&lean, 115) > 0.0 && at(&joseph, 115) > 0.0);
    let dev = |a: &ekf::Replay, b: &ekf::Replay| sweep::pose_errors(a, b);
    let (lj, lp) = (dev(&lean, &joseph), dev(&lean, &published));
    eprintln!(
        "f64-lean vs Joseph: {:.3e} mm, {:.3e} deg; vs published: {:.3e} mm, {:.3e} deg",
        lj.max_pos_mm, lj.max_att_deg, lp.max_pos_mm, lp.max_att_deg
    );
    assert!(lj.max_pos_mm < 0.05 && lj.max_att_deg < 1e-3, "lean vs Joseph: {lj:?}");
    assert!(lp.max_pos_mm > 1.0 && lp.max_att_deg > 0.5, "lean vs published: {lp:?}");
}

/// `qekf sweep --attribute W`: with every buffer 12 bits wider the error nearly vanishes, and
/// some buffer alone at W brings most of it back (the attribution finds where the bits go).
#[test]
fn attribution_finds_the_buffers_that_cost_the_bits() {
    let (setup, trace) = (Setup::vendored().unwrap(), Trace::vendored().unwrap());
    let set = [SetRun { label: "vendored", trace: &trace, policy: LossPolicy::ReuseLast }];
    let ranges = Ranges::shipped().unwrap();
    let rows = sweep::attribute(&setup, &set, &ranges, 24, &cfg(), || {}).unwrap();
    assert_eq!(rows.len(), qekf::qmodel::Buf::COUNT + 1);
    let (floor, worst) = (rows[0].1.errors.max_pos_mm, rows[1..].iter().map(|r| r.1.errors.max_pos_mm).fold(0.0f64, f64::max));
    assert!(rows[0].0.is_none() && floor < 1e-3, "all buffers wider: {floor} mm");
    assert!(worst > 20.0 * floor, "no buffer stands out: {worst} mm against {floor}");
    assert!(rows.iter().all(|r| !r.1.diverged));
}

/// The same imu-only marker loss through the deployed filter (`qekf_core::filter`, what the
/// firmware runs): the M3 flags the same steps as the fixed engine, clamps P~ and recovers; with
/// the hot spots on the rtl coprocessor behind the driver (P~'s diagonal read back, the clamp
/// written over the bus) the states and the flagged steps are the software's, word for word.
#[test]
fn m3_filter_flags_the_imu_only_marker_loss_and_recovers() {
    use qekf::m3::{self, M3Options};
    let setup = Setup::vendored().unwrap();
    let truth = Truth::load(simulate::vendored_truth(2)).unwrap();
    let cfg_sim = SimConfig { losses: Scenario::MarkerLoss.loss_windows(), noise: NoiseModel::from_setup(&setup), ..SimConfig::new(&setup, 7) };
    let trace = simulate::simulate(&setup, &truth, &cfg_sim).unwrap().trace;
    let ranges = Ranges::shipped().unwrap();
    let plan = ranges.plan(VALIDATED_WORD_BITS, Rounding::Nearest, DEFAULT_MARGIN_BITS).unwrap();
    let o = M3Options { policy: LossPolicy::ImuOnly, ..M3Options::firmware(&setup) };
    let sw = m3::run(&setup, &trace, plan.words(), &o, qekf_core::filter::Software, |_| {}).unwrap();
    // The fixed engine on the same plan flags the same steps.
    let mut f = Filter::new(setup.clone(), Variant::Published, LossPolicy::ImuOnly, FixedEngine::fixed(&plan, UpdateForm::Symmetric));
    f.initialise(&trace.samples[0]);
    let mut fixed_flagged = Vec::new();
    for s in &trace.samples[1..] {
        let before = f.stats.out_of_envelope;
        f.step(s);
        if f.stats.out_of_envelope > before {
            fixed_flagged.push(s.k);
        }
    }
    eprintln!("m3: {} flagged steps {:?}; fixed engine {:?}", sw.out_of_envelope.len(), sw.out_of_envelope, fixed_flagged);
    assert!(!sw.out_of_envelope.is_empty(), "the loss was not flagged");
    assert_eq!(sw.out_of_envelope.len(), sw.stats.out_of_envelope);
    assert_eq!(sw.out_of_envelope, fixed_flagged, "the M3 and the fixed engine flag different steps");
    assert!(sw.stats.camera_reused > 0, "past the envelope the last marker set is held");
    assert_eq!((sw.stats.cholesky_failures, sw.stats.host_failures, sw.saturations), (0, 0, 0));
    // Recovered: from 25 samples after the last loss on, within the target of f64 on the
    // inputs the M3 sees (the packets' counts and whole pixels).
    let packets = m3::as_packets(&trace).unwrap();
    let lean = ekf::replay(
        &mut Filter::new(setup.clone(), Variant::Published, LossPolicy::ImuOnly, F64Lean::f64(ranges.scaling.clone(), UpdateForm::Symmetric)),
        &packets,
        |_| {},
    );
    let (mut dp, mut da) = (0.0f64, 0.0f64);
    for (row, r) in sw.rows.iter().zip(&lean.rows).filter(|(_, r)| r.k >= 240) {
        let (p, a) = ekf::filter::pose_deviation(&row.x, &r.x);
        dp = dp.max(p);
        da = da.max(a);
    }
    eprintln!("m3 after k = 240: {dp:.3e} mm, {da:.3e} deg");
    assert!(dp <= TARGET_MM && da <= TARGET_DEG, "{dp} mm, {da} deg after the loss");

    // The rtl coprocessor behind the driver, over the first two losses (k <= 90: flagged at
    // 73 and 85).
    let mut head = trace.clone();
    head.samples.truncate(91);
    let sw = m3::run(&setup, &head, plan.words(), &o, qekf_core::filter::Software, |_| {}).unwrap();
    assert!(sw.out_of_envelope.len() >= 2, "{:?}", sw.out_of_envelope);
    let image = qekf::hw::ucode::UcodeImage::for_plan(&plan, 1).unwrap();
    let bus = qekf::hw::rtl::SharedBus(std::rc::Rc::new(std::cell::RefCell::new(qekf::hw::rtl::AhbMaster::new(&image).unwrap())));
    let driver = qekf_driver::Driver::init(bus, plan.word_bits).unwrap();
    let hw = m3::run(&setup, &head, plan.words(), &o, qekf_driver::CoprocHotSpots::new(driver), |_| {}).unwrap();
    assert_eq!(hw.out_of_envelope, sw.out_of_envelope);
    assert!(hw.states == sw.states, "the rtl coprocessor's states differ from the software's");
    assert_eq!(hw.lines, sw.lines);
}
