use qekf::ekf::{self, Filter, LossPolicy, Variant};
use qekf::qmodel::{FixedEngine, Ranges, UpdateForm};
fn main() {
    let setup = qekf::setup::Setup::vendored().unwrap();
    let trace = qekf::trace::Trace::vendored().unwrap();
    for w in [16u32, 17, 18, 19] {
        for form in [UpdateForm::Symmetric, UpdateForm::Published] {
            let plan = Ranges::shipped().unwrap().plan(w, qekf_core::qformat::Rounding::Nearest, 1).unwrap();
            let mut f = Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, FixedEngine::fixed(&plan, form)).with_gate(None);
            f.initialise(&trace.samples[0]);
            let fails: Vec<usize> = (1..=4).filter(|&k| f.step(&trace.samples[k]).failure.is_some()).collect();
            println!("W {w} {form:?}: failing steps {fails:?}");
        }
    }
}
