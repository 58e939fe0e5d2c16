//! Properties of the f64 filter over random inputs: the real trace with random perturbations and
//! random lost samples. q stays unit-norm, P symmetric and its diagonal non-negative; lost inputs
//! follow the loss policy.

use nalgebra::Vector3;
use proptest::prelude::*;
use qekf::ekf::{model::StateMat, CovForm, CovarianceEngine, F64Published, Filter, LossPolicy, Source, Variant};
use qekf::setup::Setup;
use qekf::trace::{Sample, Trace};

#[derive(Debug, Clone)]
struct Perturb {
    gyro: [f64; 3],
    acc: [f64; 3],
    pixel: [f64; 8],
    lose_imu: bool,
    lose_marker: Option<usize>,
}

fn perturb() -> impl Strategy<Value = Perturb> {
    (
        prop::array::uniform3(-0.05f64..0.05),
        prop::array::uniform3(-0.3f64..0.3),
        prop::array::uniform8(-3.0f64..3.0),
        prop::bool::weighted(0.1),
        prop::option::weighted(0.15, 0usize..4),
    )
        .prop_map(|(gyro, acc, pixel, lose_imu, lose_marker)| Perturb { gyro, acc, pixel, lose_imu, lose_marker })
}

fn perturbed_trace(p: &[Perturb]) -> Trace {
    let base = Trace::vendored().unwrap();
    let samples = base
        .samples
        .iter()
        .zip(p)
        .map(|(s, p)| {
            let mut s: Sample = *s;
            if let Some(imu) = s.imu.as_mut() {
                imu.gyro += Vector3::from(p.gyro);
                imu.acc += Vector3::from(p.acc);
            }
            for (i, m) in s.markers.iter_mut().enumerate() {
                if let Some(m) = m.as_mut() {
                    m.x += p.pixel[2 * i];
                    m.y += p.pixel[2 * i + 1];
                }
            }
            if p.lose_imu {
                s.imu = None;
            }
            if let Some(i) = p.lose_marker {
                s.markers[i] = None;
            }
            s
        })
        .collect();
    Trace { source: "perturbed".into(), samples }
}

fn policy() -> impl Strategy<Value = LossPolicy> {
    prop_oneof![Just(LossPolicy::ReuseLast), Just(LossPolicy::ImuOnly)]
}

fn form() -> impl Strategy<Value = CovForm> {
    prop_oneof![Just(CovForm::Published), Just(CovForm::Symmetric), Just(CovForm::Joseph)]
}

fn variant() -> impl Strategy<Value = Variant> {
    prop_oneof![Just(Variant::Published), Just(Variant::Corrected)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn quaternion_unit_p_symmetric_diag_nonnegative(p in prop::collection::vec(perturb(), 2..80), policy in policy(), variant in variant(), form in form()) {
        let trace = perturbed_trace(&p);
        let mut f = Filter::new(Setup::vendored().unwrap(), variant, policy, F64Published::with_form(&StateMat::zeros(), form));
        f.initialise(&trace.samples[0]);
        let mut last_complete = trace.samples[0].markers_complete();
        let mut imu_seen = trace.samples[0].imu.is_some();
        for (k, s) in trace.samples.iter().enumerate().skip(1) {
            let report = f.step(s);
            prop_assert!(report.failure.is_none(), "step {k}: {:?}", report.failure);
            // the loss policy
            let complete = s.markers_complete();
            let expected_camera = match (complete, policy) {
                (Some(_), _) => Source::Fresh,
                (None, LossPolicy::ReuseLast) if last_complete.is_some() => Source::Reused,
                (None, _) => Source::Absent,
            };
            if complete.is_some() {
                last_complete = complete;
            }
            prop_assert_eq!(report.camera, expected_camera, "step {}", k);
            // Until the first IMU sample there is nothing to update with: prediction only.
            let expected_imu = match (s.imu.is_some(), imu_seen) {
                (true, _) => Source::Fresh,
                (false, true) => Source::Reused,
                (false, false) => Source::Absent,
            };
            imu_seen |= s.imu.is_some();
            prop_assert_eq!(report.imu, expected_imu, "step {}", k);
            let expected_rows = match (expected_imu, expected_camera) {
                (Source::Absent, _) => 0,
                (_, Source::Absent) => 6,
                _ => 14,
            };
            prop_assert_eq!(report.rows, expected_rows, "step {}", k);
            // the state
            let qn = f.x.fixed_rows::<4>(0).norm();
            prop_assert!((qn - 1.0).abs() < 1e-12, "step {}: |q| = {}", k, qn);
            let pm = f.engine.covariance();
            let scale = pm.abs().max();
            let asym = (pm - pm.transpose()).abs().max();
            // The symmetric forms mirror one triangle: exactly symmetric. The published
            // (I - K C) P drifts by rounding (~1e-12 of max |P| on the real trace, past 1e-10 within a few steps of perturbed
            // input: the reason the fixed-point engines use a symmetric form); bound it loosely.
            let bound = if form == CovForm::Published { 1e-6 * scale } else { 0.0 };
            prop_assert!(asym <= bound, "step {}, {:?}: asymmetry {:e} of {:e}", k, form, asym, scale);
            for i in 0..25 {
                prop_assert!(pm[(i, i)] >= 0.0, "step {}: P{}_{} = {:e}", k, i, i, pm[(i, i)]);
            }
        }
    }
}

#[test]
fn a_trace_that_starts_without_imu_or_markers_predicts_until_it_has_them() {
    let mut trace = Trace::vendored().unwrap();
    trace.samples.truncate(10);
    for s in &mut trace.samples[..4] {
        s.imu = None;
        s.markers = [None; 4];
    }
    let mut f = Filter::new(Setup::vendored().unwrap(), Variant::Published, LossPolicy::ReuseLast, F64Published::new(&StateMat::zeros()));
    let r = qekf::ekf::replay(&mut f, &trace, |_| {});
    assert_eq!(r.reports[0].rows, 0, "no IMU ever seen: prediction only");
    assert_eq!(r.reports[0].imu, Source::Absent);
    assert_eq!(r.reports[3].rows, 14, "sample 4 has everything");
    assert_eq!(r.stats.imu_absent, 3);
    assert!(r.rows.iter().all(|row| row.x.iter().all(|v| v.is_finite())));
}
