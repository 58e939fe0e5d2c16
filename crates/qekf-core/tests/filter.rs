//! Unit tests of `qekf_core::filter`: the input conversions, the whitening weights, the loss
//! policy, the Cholesky-failure path, the metering and the comparison lines. The whole filter
//! over the vendored trace, against the f64 filter and `--engine fixed`, is tested in the root
//! crate (`tests/firmware_filter.rs`).

use proptest::prelude::*;
use qekf_core::filter::{
    self, whitening_weight, ConfigError, Filter, FilterConfig, InputScale, LossPolicy, Meter, NoMeter, Outcome, Phase, Sample, Source, Weight,
};
use qekf_core::host::{self, HostConfig, SetupF64, Variant};
use qekf_core::plan::{PlanError, PlanWords};
use qekf_core::program::{Buf, UpdateForm, N_STATE};
use qekf_core::protocol::{ImuSample, ImuScale, MarkerSet};
use qekf_core::qformat::{QFormat, Rounding};

/// A setup like the vendored one (`data/stewart/setup.toml`, rounded).
fn setup() -> SetupF64 {
    SetupF64 {
        ts: 1.2,
        gravity: [0.0, 0.0, 9.81],
        r_imu: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        o_imu: [0.698, 0.499, 0.556],
        k_int: [[812.5, 0.0, 322.4], [0.0, 816.0, 239.4], [0.0, 0.0, 1.0]],
        r_cam: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
        markers: [[0.801, 0.4995, 0.0], [0.701, 0.3995, 0.0], [0.601, 0.4995, 0.0], [0.701, 0.5995, 0.1]],
        qx_diag: std::array::from_fn(|i| if i < 19 { 1e-5 } else { 0.0 }),
        qz_diag: [1.7e-5, 1.6e-5, 1.8e-5, 5.2e-5, 3.5e-5, 1.7e-4, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3],
    }
}

/// The vendored plan's formats (`firmware/src/plan_generated.rs`) with 6 more bits each.
fn plan() -> PlanWords {
    let frac = [18, 16, 16, 23, 12, 13, 19, 11, 8, 16, 24, 8, 18, 11, 19, 12, 24, 17, 15, 16];
    PlanWords {
        word_bits: 32,
        rounding: Rounding::Nearest,
        formats: frac.map(|f| QFormat::new(32, f + 6).unwrap()),
        state_exp: [-5, -10, -10, -10, -8, -8, -8, -7, -7, -7, -12, -11, -12, -7, -7, -7, -7, -7, -7, 0, 0, 0, 0, 0, 0],
        meas_exp: [0; 14],
        whiten: true,
        state_bump: [0; N_STATE],
        p_clamp: PlanWords::unit_p_clamp(QFormat::new(32, frac[qekf_core::program::Buf::P as usize] + 6).unwrap()),
    }
}

fn x0() -> [i32; N_STATE] {
    let mut x = [0.0; N_STATE];
    x[0] = 1.0;
    x[10..13].copy_from_slice(&[0.70, 0.50, 0.56]);
    filter::state_from_f64(&x).unwrap()
}

fn config(policy: LossPolicy) -> FilterConfig {
    FilterConfig {
        host: HostConfig::from_f64(&setup()).unwrap(),
        plan: plan(),
        variant: Variant::Published,
        form: UpdateForm::Symmetric,
        policy,
        gate: Some(qekf_core::gate::DEFAULT_THRESHOLDS),
    }
}

fn new_filter(policy: LossPolicy) -> Filter {
    Filter::new(config(policy), x0()).unwrap()
}

fn conv() -> InputScale {
    InputScale::new(&ImuScale::LSM6DS3H).unwrap()
}

/// A sample at rest: gravity on z, markers about where the camera sees them from x0.
fn imu_at_rest() -> [i32; 6] {
    conv().imu(&ImuSample { gyro: [3, -2, 1], acc: [10, -20, 16393] })
}

fn markers() -> [[i32; 2]; 4] {
    InputScale::markers(&MarkerSet { uv: [[183, 237], [328, 91], [474, 237], [327, 415]] }).unwrap()
}

fn value(f: QFormat, raw: i64) -> f64 {
    f.to_f64(raw)
}

// ------------------------------------------------------------------------ inputs

/// Every i16 count converts to the nearest word of count * sensitivity (the sensitivity's
/// own rounding, 2^-47 relative, moves no result by more than a tiny fraction of an ulp).
#[test]
fn imu_counts_round_to_nearest_word() {
    let scale = ImuScale::LSM6DS3H;
    let c = conv();
    for (k, f, w) in [(scale.gyro_rad_s_per_lsb(), host::RATE, c.gyro), (scale.acc_m_s2_per_lsb(), host::ACCEL, c.acc)] {
        assert!((1i64 << 46..1i64 << 47).contains(&w.mantissa), "{w:?}");
        assert!((value(QFormat::new(64, w.frac_bits).unwrap(), w.mantissa) / k - 1.0).abs() < 1e-14);
        for count in (i16::MIN..=i16::MAX).step_by(7).chain([i16::MIN, -1, 0, 1, i16::MAX]) {
            let s = ImuSample { gyro: [count; 3], acc: [count; 3] };
            let words = c.imu(&s);
            let got = if f == host::RATE { words[0] } else { words[3] };
            let exact = f64::from(count) * k;
            let err = (value(f, got.into()) - exact).abs();
            assert!(err <= f.resolution() * (0.5 + 1e-6), "count {count}: error {err:e}");
        }
    }
}

#[test]
fn marker_sets_convert_exactly_or_count_as_lost() {
    let m = MarkerSet { uv: [[0, 1], [639, 479], [2047, 2047], [100, 200]] };
    let px = InputScale::markers(&m).unwrap();
    assert_eq!(px[1], [639 << 20, 479 << 20]);
    assert_eq!(px[2], [2047 << 20, 2047 << 20]);
    let mut lost = m;
    lost.uv[3][1] = MarkerSet::NOT_SEEN;
    assert_eq!(InputScale::markers(&lost), None);
    let mut wide = m;
    wide.uv[0][0] = 2048; // does not fit host::PIXEL (+-2048 px)
    assert_eq!(InputScale::markers(&wide), None);
    let s = conv().sample(None, &m);
    assert_eq!((s.imu, s.markers), (None, Some(px)));
}

#[test]
fn x0_must_fit_its_formats() {
    let mut x = [0.0; N_STATE];
    x[10] = 9.0; // p outside Q4.28
    assert!(filter::state_from_f64(&x).is_err());
    x[10] = f64::NAN;
    assert!(filter::state_from_f64(&x).is_err());
}

// ------------------------------------------------------------------------ whitening

proptest! {
    /// w = Qz^-1/2 within 2^-28 (relative), mantissa normalised to (2^29, 2^30].
    #[test]
    fn whitening_weight_is_the_inverse_square_root(e in -40.0..0.9f64) {
        let qz = 2f64.powf(e);
        let raw = host::VARIANCE.from_f64(qz, Rounding::Nearest).unwrap().0;
        let w = whitening_weight(raw).unwrap();
        prop_assert!(w.mantissa > 1 << 29 && w.mantissa <= 1 << 30, "{:?}", w);
        let wv = value(QFormat::new(64, w.frac_bits).unwrap(), w.mantissa);
        let exact = 1.0 / value(host::VARIANCE, raw).sqrt();
        prop_assert!((wv / exact - 1.0).abs() < 2f64.powi(-28), "qz {:e}: w {} vs {}", qz, wv, exact);
    }
}

#[test]
fn whitening_gives_unit_measurement_noise() {
    let f = new_filter(LossPolicy::ReuseLast);
    // w^2 is within 2^-27 (relative) of 1 / Qz.
    let fr = f.arith.fmt(Buf::R);
    for r in f.mem.r {
        assert!((value(fr, r) - 1.0).abs() <= 2f64.powi(-27) + fr.resolution() / 2.0, "R~ = {}", value(fr, r));
    }
    // Without whitening: R~ = Qz, W = 1.
    let mut cfg = config(LossPolicy::ReuseLast);
    cfg.plan.whiten = false;
    let f = Filter::new(cfg, x0()).unwrap();
    assert!(f.weights.iter().all(|&w| w == Weight::ONE));
    let fr = f.arith.fmt(Buf::R);
    assert!((value(fr, f.mem.r[6]) - 1e-3).abs() <= fr.resolution());
}

#[test]
fn bad_plans_and_variances_are_errors() {
    let mut cfg = config(LossPolicy::ReuseLast);
    cfg.plan.formats[Buf::S as usize] = QFormat { word_bits: 24, frac_bits: 8 };
    assert_eq!(Filter::new(cfg, x0()).err(), Some(ConfigError::Plan(PlanError::Format(Buf::S))));
    let mut cfg = config(LossPolicy::ReuseLast);
    cfg.plan.state_exp[3] = 41;
    assert_eq!(Filter::new(cfg, x0()).err(), Some(ConfigError::Plan(PlanError::StateExp(3))));
    let mut cfg = config(LossPolicy::ReuseLast);
    cfg.host.qz_diag[7] = 0;
    assert!(matches!(Filter::new(cfg, x0()), Err(ConfigError::Host(_))));
    let mut cfg = config(LossPolicy::ReuseLast);
    cfg.plan.state_bump[10] = 5;
    assert_eq!(Filter::new(cfg, x0()).err(), Some(ConfigError::Plan(PlanError::StateBump(10))));
    let mut cfg = config(LossPolicy::ReuseLast);
    cfg.plan.state_bump[12] = -1;
    assert_eq!(Filter::new(cfg, x0()).err(), Some(ConfigError::Plan(PlanError::StateBump(12))));
    let mut cfg = config(LossPolicy::ReuseLast);
    cfg.plan.p_clamp[4] = cfg.plan.p_limit_word(4) + 1;
    assert_eq!(Filter::new(cfg, x0()).err(), Some(ConfigError::Plan(PlanError::PClamp(4))));
    let mut cfg = config(LossPolicy::ReuseLast);
    cfg.plan.p_clamp[0] = -1;
    assert_eq!(Filter::new(cfg, x0()).err(), Some(ConfigError::Plan(PlanError::PClamp(0))));
}

// ------------------------------------------------------------------------ envelope

/// A step that ends with some P~_ii above its limit (4^-bump) is counted, that state's row and
/// column of P~ are clamped (P~_ii <- p_clamp, the rest 0), the next update runs ungated, and
/// the steps after it are back inside.
#[test]
fn past_the_envelope_p_is_clamped_and_the_step_counted() {
    let mut cfg = config(LossPolicy::ImuOnly);
    let p_frac = cfg.plan.formats[Buf::P as usize].frac_bits;
    let i = 11;
    // State i's limit is 1 (no bump: 4^-0), its clamp 1/2; with a bump of 2 the limit is 1/16.
    assert_eq!(cfg.plan.p_limit_word(i), 1 << p_frac);
    cfg.plan.state_bump[i] = 2;
    assert_eq!(cfg.plan.p_limit_word(i), 1 << (p_frac - 4));
    cfg.plan.state_bump[i] = 0;
    cfg.plan.p_clamp[i] = 1 << (p_frac - 1);
    let s = Sample { imu: Some(imu_at_rest()), markers: Some(markers()) };
    let mut f = Filter::new(cfg, x0()).unwrap();
    f.initialise(&s);
    f.step(&s);
    assert_eq!(f.stats.out_of_envelope, 0, "P~0 = 0 and one step stay inside");
    // Grow P~_ii past the limit, with a correlation to clamp away.
    f.mem.p[i][i] = cfg.plan.p_limit_word(i) * 3;
    f.mem.p[i][2] = 1 << (p_frac - 12);
    f.mem.p[20][i] = -(1 << (p_frac - 12));
    // Without the camera the update cannot shrink P~_ii below the limit in one step.
    let imu_only = Sample { imu: Some(imu_at_rest()), markers: None };
    let r = f.step(&imu_only);
    assert_eq!(r.outcome, Outcome::Updated);
    assert_eq!(f.stats.out_of_envelope, 1);
    assert!(f.left_envelope);
    assert_eq!(f.mem.p[i][i], cfg.plan.p_clamp[i]);
    assert!((0..N_STATE).filter(|&j| j != i).all(|j| if j < i { f.mem.p[i][j] == 0 } else { f.mem.p[j][i] == 0 }), "row and column {i} zeroed");
    // The next update runs ungated and, the camera absent past the envelope under imu-only,
    // reuses the last complete marker set; from the clamp the filter stays inside.
    let r = f.step(&imu_only);
    assert_eq!((r.camera, r.rows, r.outcome), (Source::Reused, 14, Outcome::Updated));
    assert_eq!(f.last_gate, None, "the step after the envelope is left runs ungated");
    assert_eq!(f.stats.out_of_envelope, 1);
    assert!(!f.left_envelope);
    // Gated again, and a complete marker set ends the reuse.
    f.step(&s);
    assert!(f.last_gate.is_some(), "then gated again");
    let r = f.step(&imu_only);
    assert_eq!((r.camera, r.rows), (Source::Absent, 6));
}

// ------------------------------------------------------------------------ loss policy

#[test]
fn without_any_imu_sample_the_step_only_predicts() {
    let mut f = new_filter(LossPolicy::ReuseLast);
    f.initialise(&Sample::default());
    let r = f.step(&Sample { imu: None, markers: Some(markers()) });
    assert_eq!(r, filter::StepReport { imu: Source::Absent, camera: Source::Fresh, rows: 0, outcome: Outcome::NoImu });
    assert!(f.p_diag()[..19].iter().all(|&p| p > 0), "P~ is predicted: {:?}", f.p_diag());
    assert_eq!(f.stats.imu_absent, 1);
}

#[test]
fn reuse_last_reuses_the_imu_sample_and_the_last_complete_marker_set() {
    let mut f = new_filter(LossPolicy::ReuseLast);
    f.initialise(&Sample { imu: Some(imu_at_rest()), markers: None });
    // No complete marker set yet: the 6 IMU rows.
    let r = f.step(&Sample { imu: None, markers: None });
    assert_eq!((r.imu, r.camera, r.rows, r.outcome), (Source::Reused, Source::Absent, 6, Outcome::Updated));
    let r = f.step(&Sample { imu: Some(imu_at_rest()), markers: Some(markers()) });
    assert_eq!((r.imu, r.camera, r.rows), (Source::Fresh, Source::Fresh, 14));
    // A lost marker: the previous complete set.
    let r = f.step(&Sample { imu: Some(imu_at_rest()), markers: None });
    assert_eq!((r.imu, r.camera, r.rows), (Source::Fresh, Source::Reused, 14));
    assert_eq!((f.stats.steps, f.stats.imu_reused, f.stats.camera_reused, f.stats.camera_absent), (3, 1, 1, 1));
}

#[test]
fn reused_inputs_are_the_previous_ones() {
    // A lost IMU sample (markers lost too) gives the same step as repeating the last ones.
    let (a, b) = (imu_at_rest(), markers());
    let mut lost = new_filter(LossPolicy::ReuseLast);
    let mut repeated = new_filter(LossPolicy::ReuseLast);
    for f in [&mut lost, &mut repeated] {
        f.initialise(&Sample { imu: Some(a), markers: Some(b) });
        f.step(&Sample { imu: Some(a), markers: Some(b) });
    }
    lost.step(&Sample { imu: None, markers: None });
    repeated.step(&Sample { imu: Some(a), markers: Some(b) });
    assert_eq!((lost.x, lost.p_diag()), (repeated.x, repeated.p_diag()));
}

#[test]
fn imu_only_drops_the_camera_rows_when_a_marker_is_lost() {
    let mut f = new_filter(LossPolicy::ImuOnly);
    f.initialise(&Sample { imu: Some(imu_at_rest()), markers: Some(markers()) });
    let r = f.step(&Sample { imu: Some(imu_at_rest()), markers: None });
    assert_eq!((r.camera, r.rows, r.outcome), (Source::Absent, 6, Outcome::Updated));
    let r = f.step(&Sample { imu: Some(imu_at_rest()), markers: Some(markers()) });
    assert_eq!((r.camera, r.rows), (Source::Fresh, 14));
}

// ------------------------------------------------------------------------ failures

/// With Qx = 0 and P0 = 0, P~ stays 0, so S = R~; R~ rounds to 0 in a coarse R format
/// (unwhitened Qz = 1e-3 at 4 fraction bits): the Cholesky fails at pivot 0, the step keeps
/// the predicted state and P~, and the failure is counted.
#[test]
fn cholesky_failure_keeps_the_predicted_state() {
    let mut cfg = config(LossPolicy::ReuseLast);
    cfg.host.qx_diag = [0; N_STATE];
    cfg.plan.whiten = false;
    cfg.plan.formats[Buf::R as usize] = QFormat::new(32, 4).unwrap();
    let mut f = Filter::new(cfg, x0()).unwrap();
    f.initialise(&Sample { imu: Some(imu_at_rest()), markers: None });
    let mut want = host::predict(&f.x, &cfg.host).unwrap().0;
    host::normalise_quaternion(&mut want).unwrap();
    let r = f.step(&Sample { imu: Some(imu_at_rest()), markers: None });
    assert_eq!(r.outcome, Outcome::CholeskyFailed { pivot: 0 });
    assert_eq!(r.rows, 6);
    assert_eq!(f.x, want);
    assert_eq!(f.p_diag(), [0; N_STATE]);
    assert_eq!((f.stats.cholesky_failures, f.stats.host_failures), (1, 0));
    // The filter goes on.
    let r = f.step(&Sample { imu: Some(imu_at_rest()), markers: None });
    assert_eq!(r.outcome, Outcome::CholeskyFailed { pivot: 0 });
    assert_eq!(f.stats.cholesky_failures, 2);
}

/// A state outside its host format (p beyond the +-8 m of Q4.28) is a counted host failure;
/// the step keeps the previous state.
#[test]
fn host_failures_keep_the_state() {
    let mut x = x0();
    x[host::idx::P] = i32::MAX - 10;
    x[host::idx::V] = i32::MAX; // p + Ts v overflows Q4.28
    let mut f = Filter::new(config(LossPolicy::ReuseLast), x).unwrap();
    f.initialise(&Sample { imu: Some(imu_at_rest()), markers: None });
    let r = f.step(&Sample::default());
    assert!(matches!(r.outcome, Outcome::Host(_)), "{r:?}");
    assert_eq!((f.x, f.stats.host_failures), (x, 1));
}

// ------------------------------------------------------------------------ metering, lines

/// Records the phases run.
#[derive(Default)]
struct Recorder(Vec<Phase>);

impl Meter for Recorder {
    fn run<R>(&mut self, phase: Phase, f: impl FnOnce() -> R) -> R {
        self.0.push(phase);
        f()
    }
}

#[test]
fn metered_steps_are_the_same_steps() {
    let mut a = new_filter(LossPolicy::ReuseLast);
    let mut b = new_filter(LossPolicy::ReuseLast);
    let s = Sample { imu: Some(imu_at_rest()), markers: Some(markers()) };
    a.initialise(&s);
    b.initialise(&s);
    let mut rec = Recorder::default();
    for _ in 0..3 {
        let ra = a.step_metered(&s, &mut rec);
        let rb = b.step_metered(&s, &mut NoMeter);
        assert_eq!(ra, rb);
        assert_eq!((a.x, a.p_diag()), (b.x, b.p_diag()));
    }
    use Phase::*;
    // ... then the envelope check: P~'s diagonal read back (from a coprocessor) and compared as
    // it arrives; the clamp (Host) runs only past the envelope, which a rest step is not.
    assert_eq!(&rec.0[..9], &[Host, Scaling, HotSpots, Host, Scaling, HotSpots, Scaling, Host, HotSpots]);
    assert_eq!(rec.0.len(), 27);
    assert_eq!(a.macs.total(), 14_222);
}

#[test]
fn state_lines_are_integers_in_a_fixed_layout() {
    let mut f = new_filter(LossPolicy::ReuseLast);
    let s = Sample { imu: Some(imu_at_rest()), markers: Some(markers()) };
    f.initialise(&s);
    let init = f.line(0, None).to_string();
    assert!(init.starts_with("state,0,init,0,-,-,1073741824,0,"), "{init}");
    let r = f.step(&s);
    let line = f.line(1, Some(&r)).to_string();
    let fields: Vec<&str> = line.split(',').collect();
    assert_eq!(&fields[..6], &["state", "1", "ok", "14", "f", "f"]);
    assert_eq!(fields.len(), 6 + 2 * N_STATE);
    for (i, v) in fields[6..6 + N_STATE].iter().enumerate() {
        assert_eq!(v.parse::<i32>().unwrap(), f.x[i]);
    }
    for (i, v) in fields[6 + N_STATE..].iter().enumerate() {
        assert_eq!(v.parse::<i64>().unwrap(), f.p_diag()[i]);
    }
}
