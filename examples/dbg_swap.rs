use qekf::ekf::{self, F64Published, Filter, LossPolicy, Variant};
fn main() {
    let setup = qekf::setup::Setup::vendored().unwrap();
    let mut t = qekf::trace::Trace::vendored().unwrap();
    t.samples[100].markers.swap(0, 2);
    for (th, name) in [(qekf_core::gate::DEFAULT_THRESHOLDS, "default"), (qekf_core::gate::Thresholds::OPEN, "open")] {
        let mut f = Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, F64Published::new(&Default::default())).with_gate(Some(th));
        let r = ekf::replay(&mut f, &t, |_| {});
        for k in 99..104 { println!("{name} k {} rej {:b} nis {:?}", k + 1, r.reports[k].gate.rejected, r.reports[k].gate.nis.map(|v| v.round())); }
    }
}
