//! One f64 EKF step (prediction + 14-row update) on the real trace, per covariance form, with
//! the innovation gate on (the default) and off (the published filter).
//! The published C code takes about 58 us per step on this machine class.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use qekf::ekf::{model::StateMat, CovForm, F64Published, Filter, LossPolicy, Variant};
use qekf::setup::Setup;
use qekf::trace::Trace;

fn step(c: &mut Criterion) {
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    for (form, gate) in [(CovForm::Published, true), (CovForm::Published, false), (CovForm::Symmetric, true)] {
        // Warm the filter up to a realistic covariance (k = 100), then time single steps.
        let mut f = Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, F64Published::with_form(&StateMat::zeros(), form));
        if !gate {
            f = f.with_gate(None);
        }
        f.initialise(&trace.samples[0]);
        for s in &trace.samples[1..100] {
            f.step(s);
        }
        let sample = trace.samples[100];
        let x = f.x;
        let p = qekf::ekf::CovarianceEngine::covariance(&f.engine);
        let name = format!("f64 step, 14 rows, {form:?}, gate {}", if gate { "on" } else { "off" });
        c.bench_function(&name, |b| {
            b.iter(|| {
                f.x = x;
                qekf::ekf::CovarianceEngine::reset(&mut f.engine, &p);
                black_box(f.step(black_box(&sample)));
            })
        });
    }
}

criterion_group!(benches, step);
criterion_main!(benches);
