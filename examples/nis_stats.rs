//! Prints the leave-one-out NIS statistics of a trace and the thresholds they give.
use qekf::ekf::gate::{chi2_upper_quantile, NisSamples};
use qekf::ekf::LossPolicy;
use qekf_core::gate::Kind;
fn main() {
    let setup = qekf::setup::Setup::vendored().unwrap();
    let trace = match std::env::args().nth(1) { Some(p) => qekf::trace::Trace::load(&p).unwrap(), None => qekf::trace::Trace::vendored().unwrap() };
    let s = NisSamples::collect(&setup, &trace, LossPolicy::ReuseLast);
    for k in Kind::ALL {
        println!("{}: median {:?} max {:?}", k.name(), s.quantile(k, 0.5), s.quantile(k, 1.0));
    }
    println!("q3 median {} q2 median {} q3(1e-6) {} q2(1e-6) {}", chi2_upper_quantile(3, 0.5), chi2_upper_quantile(2, 0.5), chi2_upper_quantile(3, 1e-6), chi2_upper_quantile(2, 1e-6));
    println!("{:?}", s.derive());
}
