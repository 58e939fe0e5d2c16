//! Throughput of the Q-format model: one prediction and one 14-row update of the hot-spot
//! program, bit-exact fixed point (W = 26 and 32) against the same program in f64.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use qekf::ekf::{self, CovarianceEngine, Filter, LossPolicy, Variant};
use qekf::qmodel::{F64Lean, FixedEngine, Ranges, UpdateForm};
use qekf::setup::Setup;
use qekf::trace::Trace;
use qekf_core::qformat::Rounding;

fn bench_engine<E: CovarianceEngine + Clone>(c: &mut Criterion, name: &str, engine: E) {
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    let mut f = Filter::new(setup, Variant::Published, LossPolicy::ReuseLast, engine);
    f.initialise(&trace.samples[0]);
    for s in &trace.samples[1..100] {
        f.step(s);
    }
    let (x, engine, sample) = (f.x, f.engine.clone(), trace.samples[100]);
    c.bench_function(name, |b| {
        b.iter(|| {
            f.x = x;
            f.engine = engine.clone();
            black_box(f.step(black_box(&sample)));
        })
    });
    let _ = ekf::filter::pose_mm_deg(&f.x);
}

fn kernels(c: &mut Criterion) {
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    let ranges = Ranges::calibrate(&setup, &trace, true);
    bench_engine(c, "f64-lean step (predict + 14-row update)", F64Lean::f64(ranges.scaling.clone(), UpdateForm::Symmetric));
    for w in [26, 32] {
        let plan = ranges.plan(w, Rounding::Nearest, 1).unwrap();
        bench_engine(c, &format!("fixed W={w} step (predict + 14-row update)"), FixedEngine::fixed(&plan, UpdateForm::Symmetric));
    }
}

criterion_group!(benches, kernels);
criterion_main!(benches);
