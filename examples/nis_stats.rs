//! Prints the gate's NIS statistics of a trace and the thresholds they give.
use qekf::ekf::gate::NisSamples;
use qekf::ekf::LossPolicy;
use qekf_core::gate::Kind;
fn main() {
    let setup = qekf::setup::Setup::vendored().unwrap();
    if std::env::args().nth(1).as_deref() == Some("default") {
        println!("{:?}", qekf::ekf::gate::derive_default_thresholds(&setup).unwrap());
        return;
    }
    let trace = match std::env::args().nth(1) { Some(p) => qekf::trace::Trace::load(&p).unwrap(), None => qekf::trace::Trace::vendored().unwrap() };
    let s = NisSamples::collect(&setup, &trace, LossPolicy::ReuseLast);
    for k in Kind::ALL {
        println!("{}: median {:?} max {:?}", k.name(), s.quantile(k, 0.5), s.quantile(k, 1.0));
    }
    println!("{:?}", s.derive());
}
