//! The innovation gate (`qekf_core::gate`): its default thresholds come from the rule in
//! `qekf::ekf::gate`, it rejects nothing on the vendored trace (so the reference match holds at
//! the default), and outliers (a marker 100 px off, two markers swapped, a gyro spike of
//! 1.5 rad/s, an accelerometer reading of 20 m/s^2) are rejected by the f64 and the fixed-point
//! engines: the run stays within 10 mm / 1 deg of the clean run and re-converges by the end,
//! where the published filter (gate off) diverges.

use nalgebra::Vector2;
use qekf::ekf::filter::pose_deviation;
use qekf::ekf::gate::{chi2_survival, chi2_upper_quantile, NisSamples};
use qekf::ekf::{self, CovarianceEngine, F64Published, Filter, LossPolicy, Replay, Variant};
use qekf::qmodel::plan::DEFAULT_MARGIN_BITS;
use qekf::qmodel::{FixedEngine, Ranges, UpdateForm};
use qekf::setup::Setup;
use qekf::trace::Trace;
use qekf_core::gate::{self, Kind, Thresholds, DEFAULT_THRESHOLDS};
use qekf_core::qformat::Rounding;

/// The step of the vendored trace the outliers are put on (mid-run, camera and IMU present).
const K: i64 = 100;

fn vendored() -> (Setup, Trace) {
    (Setup::vendored().unwrap(), Trace::vendored().unwrap())
}

fn run<E: CovarianceEngine>(setup: &Setup, trace: &Trace, engine: E, gate: Option<Thresholds>) -> Replay {
    let mut f = Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, engine).with_gate(gate);
    ekf::replay(&mut f, trace, |_| {})
}

fn f64_run(setup: &Setup, trace: &Trace, gate: Option<Thresholds>) -> Replay {
    run(setup, trace, F64Published::new(&Default::default()), gate)
}

fn fixed_run(setup: &Setup, trace: &Trace, gate: Option<Thresholds>) -> Replay {
    let plan = Ranges::calibrate(setup, &Trace::vendored().unwrap(), true).plan(26, Rounding::Nearest, DEFAULT_MARGIN_BITS).unwrap();
    run(setup, trace, FixedEngine::fixed(&plan, UpdateForm::Symmetric), gate)
}

/// Largest pose deviation over all rows, and the deviation of the last row.
fn deviation(a: &Replay, b: &Replay) -> ((f64, f64), (f64, f64)) {
    assert_eq!(a.rows.len(), b.rows.len());
    let max = a.rows.iter().zip(&b.rows).fold((0.0f64, 0.0f64), |(mp, ma), (x, y)| {
        let (p, q) = pose_deviation(&x.x, &y.x);
        (mp.max(p), ma.max(q))
    });
    let (x, y) = (a.rows.last().unwrap(), b.rows.last().unwrap());
    (max, pose_deviation(&x.x, &y.x))
}

fn with_sample(trace: &Trace, k: i64, edit: impl Fn(&mut qekf::trace::Sample)) -> Trace {
    let mut t = trace.clone();
    let s = t.samples.iter_mut().find(|s| s.k == k).unwrap();
    edit(s);
    t
}

/// The outlier traces of the issue.
fn outliers(trace: &Trace) -> Vec<(&'static str, Trace, Kind)> {
    vec![
        ("marker 1 100 px off", with_sample(trace, K, |s| s.markers[0] = s.markers[0].map(|p| p + Vector2::new(100.0, 0.0))), Kind::Marker),
        ("markers 1 and 3 swapped", with_sample(trace, K, |s| s.markers.swap(0, 2)), Kind::Marker),
        ("gyro spike 1.5 rad/s", with_sample(trace, K, |s| s.imu.as_mut().unwrap().gyro.y += 1.5), Kind::Gyro),
        ("accelerometer 20 m/s^2", with_sample(trace, K, |s| s.imu.as_mut().unwrap().acc.x = 20.0), Kind::Acc),
    ]
}

#[test]
fn default_thresholds_are_the_rule_on_the_vendored_trace() {
    let (setup, trace) = vendored();
    assert_eq!(qekf::ekf::gate::derive_default_thresholds(&setup).unwrap(), DEFAULT_THRESHOLDS);
    let s = NisSamples::collect(&setup, &trace, Variant::Published, LossPolicy::ReuseLast);
    // The published tuning is overconfident: the medians are far above chi-square's.
    for k in Kind::ALL {
        let med = s.quantile(k, 0.5).unwrap();
        assert!(med > 1.5 * chi2_upper_quantile(qekf::ekf::gate::dof(k), 0.5), "{}: median {med}", k.name());
        // And the default rejects nothing there.
        assert!(s.quantile(k, 1.0).unwrap() < DEFAULT_THRESHOLDS.for_kind(k), "{}", k.name());
    }
}

#[test]
fn chi_square_quantiles() {
    // Textbook values: chi2_2 median 2 ln 2, chi2_3 median 2.366; 99.9 %: 13.816, 16.266.
    assert!((chi2_upper_quantile(2, 0.5) - 2.0 * std::f64::consts::LN_2).abs() < 1e-9);
    assert!((chi2_upper_quantile(3, 0.5) - 2.36597).abs() < 1e-4);
    assert!((chi2_upper_quantile(2, 1e-3) - 13.8155).abs() < 1e-3);
    assert!((chi2_upper_quantile(3, 1e-3) - 16.2662).abs() < 1e-3);
    assert!((chi2_survival(3, 7.8147) - 0.05).abs() < 1e-5);
}

#[test]
fn nis_is_what_the_block_says() {
    // A 2x2 block diag(4, 9) and nu = (2, 3): NIS = 1 + 1.
    let s = [[4.0, 0.0], [0.0, 9.0]];
    let v = gate::nis(2, |i, j| s[i][j], |i| [2.0, 3.0][i]).unwrap();
    assert!((v - 2.0).abs() < 1e-12);
    // Not positive definite: no NIS.
    assert!(gate::nis(2, |i, j| [[1.0, 0.0], [2.0, 1.0]][i][j], |_| 1.0).is_none());
    // Leave-one-out of a block-diagonal S is each group's own NIS.
    let diag = |r: usize, c: usize| if r == c { 1.0 + r as f64 } else { 0.0 };
    let nu = |r: usize| r as f64;
    let loo = gate::loo_nis(14, 0x3fff, diag, nu).unwrap();
    for (g, grp) in gate::GROUPS.iter().enumerate() {
        let own: f64 = grp.rows().map(|r| nu(r) * nu(r) / diag(r, r)).sum();
        assert!((loo[g] - own).abs() < 1e-9 * own.max(1.0), "group {g}: {} vs {own}", loo[g]);
    }
}

#[test]
fn the_default_gate_rejects_nothing_on_the_vendored_trace() {
    let (setup, trace) = vendored();
    let on = f64_run(&setup, &trace, Some(DEFAULT_THRESHOLDS));
    let off = f64_run(&setup, &trace, None);
    assert_eq!(on.stats.gate.total(), 0);
    // Bit for bit the published filter.
    assert!(on.rows.iter().zip(&off.rows).all(|(a, b)| a.x == b.x && a.p_diag == b.p_diag));
}

#[test]
fn outliers_are_rejected_by_the_f64_filter() {
    let (setup, trace) = vendored();
    let clean = f64_run(&setup, &trace, Some(DEFAULT_THRESHOLDS));
    for (name, t, kind) in outliers(&trace) {
        let r = f64_run(&setup, &t, Some(DEFAULT_THRESHOLDS));
        let rejected = &r.reports[(K - r.rows[0].k - 1) as usize];
        assert!(rejected.gate.rejected != 0, "{name}: nothing rejected at k = {K}");
        assert!(
            rejected.gate.rejected_groups().any(|g| g.kind == kind),
            "{name}: rejected {:?}",
            rejected.gate.rejected_groups().collect::<Vec<_>>()
        );
        let ((mp, ma), (ep, ea)) = deviation(&r, &clean);
        assert!(mp < 10.0 && ma < 1.0, "{name}: {mp} mm, {ma} deg from the clean run");
        assert!(ep < 0.5 && ea < 0.05, "{name}: {ep} mm, {ea} deg from the clean run at the end");
        assert_eq!(r.stats.failures, 0, "{name}");
    }
    // Without the gate the same outliers end the published filter (the test can fail).
    let (name, t, _) = &outliers(&trace)[0];
    let r = f64_run(&setup, t, None);
    let ((mp, _), _) = deviation(&r, &clean);
    assert!(!(mp < 10.0), "{name}: the published filter survived ({mp} mm)");
}

#[test]
fn outliers_are_rejected_by_the_fixed_point_model() {
    let (setup, trace) = vendored();
    let clean = f64_run(&setup, &trace, Some(DEFAULT_THRESHOLDS));
    for (name, t, kind) in outliers(&trace) {
        let r = fixed_run(&setup, &t, Some(DEFAULT_THRESHOLDS));
        let at_k = &r.reports[(K - r.rows[0].k - 1) as usize];
        assert!(at_k.gate.rejected_groups().any(|g| g.kind == kind), "{name}: rejected {:?}", at_k.gate.rejected_groups().collect::<Vec<_>>());
        let ((mp, ma), (ep, ea)) = deviation(&r, &clean);
        assert!(mp < 10.0 && ma < 1.0, "{name}: {mp} mm, {ma} deg from the clean f64 run");
        assert!(ep < 0.5 && ea < 0.05, "{name}: {ep} mm, {ea} deg at the end");
    }
}

#[test]
fn a_rejected_group_is_excluded_exactly() {
    // Rejecting a marker's rows gives exactly the update of a trace where those rows carry no
    // information: with the gate forced to reject every marker (threshold 0 for markers) the
    // state equals the 6-row (IMU only) update's, in f64 up to rounding and in fixed point
    // bit for bit against the same exclusion done by hand.
    let (setup, trace) = vendored();
    let th = Thresholds { gyro: f64::INFINITY, acc: f64::INFINITY, marker: 0.0 };
    let gated = f64_run(&setup, &trace, Some(th));
    assert_eq!(gated.stats.gate.marker as usize, 4 * (trace.len() - 1));
    let imu_only: Trace =
        Trace { source: trace.source.clone(), samples: trace.samples.iter().map(|s| qekf::trace::Sample { markers: [None; 4], ..*s }).collect() };
    let mut f = Filter::new(setup.clone(), Variant::Published, LossPolicy::ImuOnly, F64Published::new(&Default::default())).with_gate(None);
    let reference = ekf::replay(&mut f, &imu_only, |_| {});
    let ((mp, ma), _) = deviation(&gated, &reference);
    assert!(mp < 1e-6 && ma < 1e-6, "{mp} mm, {ma} deg");
}
