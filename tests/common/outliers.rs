//! The outlier trace the coprocessor's gate tests share (tests/hw_coproc.rs,
//! tests/verilator_diff.rs), and thresholds low enough to reject its outliers.

use qekf::ekf::{Filter, LossPolicy, Variant};
use qekf::qmodel::{ScalingPlan, UpdateForm};
use qekf::setup::Setup;
use qekf::trace::Trace;

/// The vendored trace with outliers: marker 2 offset by 100 px at steps 4 and 9, the gyro's x
/// spiked by 1.5 rad/s at step 6.
pub fn outlier_trace() -> Trace {
    let mut t = Trace::vendored().unwrap();
    for k in [4, 9] {
        if let Some(m) = t.samples[k].markers[1].as_mut() {
            m.x += 100.0;
        }
    }
    if let Some(imu) = t.samples[6].imu.as_mut() {
        imu.gyro.x += 1.5;
    }
    t
}

/// Thresholds low enough to reject the outliers: twice the largest NIS of each kind the fixed
/// engine sees on the clean trace's first `steps` steps.
pub fn outlier_thresholds(plan: &ScalingPlan, steps: usize) -> qekf_core::gate::Thresholds {
    use qekf_core::gate::{Kind, Thresholds, GROUPS};
    let trace = Trace::vendored().unwrap();
    let mut f = Filter::new(
        Setup::vendored().unwrap(),
        Variant::Published,
        LossPolicy::ReuseLast,
        qekf::qmodel::FixedEngine::fixed(plan, UpdateForm::Symmetric),
    )
    .with_gate(Some(Thresholds::OPEN));
    f.initialise(&trace.samples[0]);
    let mut max = [0.0f64; 3];
    for s in &trace.samples[1..=steps] {
        let d = f.step(s).gate;
        for g in 0..d.evaluated as usize {
            let k = Kind::ALL.iter().position(|&k| k == GROUPS[g].kind).unwrap();
            max[k] = max[k].max(d.nis[g]);
        }
    }
    Thresholds { gyro: 2.0 * max[0], acc: 2.0 * max[1], marker: 2.0 * max[2] }
}
