//! The Table-7 numbers for the README's simulated rows: simulated sensors (the setup's noise,
//! seed 1) on the vendored truths, both variants; the Exp. 2 loss windows on exp01; the
//! generated long run; and the truths again with sensors noisier than the filter assumes
//! (Table 6 covariances against the setup's Qz, pixels rounded to integers).
//!
//! `cargo run --release --example table7` (a report, so an example: it asserts nothing).

use qekf::ekf::model::StateMat;
use qekf::ekf::{F64Published, Filter, LossPolicy, Variant};
use qekf::evaluate::{evaluate, Report};
use qekf::platform::{Platform, Pose};
use qekf::setup::Setup;
use qekf::simulate::{long_truth, simulate, vendored_truth, LongParams, NoiseModel, NoiseSource, Scenario, SimConfig, Truth};

fn setup() -> Setup {
    Setup::vendored().expect("the vendored setup")
}

fn exp(n: u32) -> Truth {
    Truth::load(vendored_truth(n)).expect("a vendored truth")
}

fn run(setup: &Setup, truth: &Truth, cfg: &SimConfig, variant: Variant) -> Report {
    let sim = simulate(setup, truth, cfg).expect("simulated sensors");
    let filter = Filter::new(setup.clone(), variant, LossPolicy::ReuseLast, F64Published::new(&StateMat::zeros()));
    evaluate(filter, &sim.trace, &sim.truth).expect("an evaluation")
}

fn main() {
    let s = setup();
    for n in 1..=3 {
        for variant in [Variant::Published, Variant::Corrected] {
            println!("== exp{n:02} normal, {variant:?}\n{}\n", run(&s, &exp(n), &SimConfig::new(&s, 1), variant));
        }
    }
    let lossy = SimConfig { losses: Scenario::MarkerLoss.loss_windows(), ..SimConfig::new(&s, 1) };
    for variant in [Variant::Published, Variant::Corrected] {
        println!("== exp01 marker-loss, {variant:?}\n{}\n", run(&s, &exp(1), &lossy, variant));
    }
    let long = long_truth(&Platform::from_setup(&s.platform).expect("the platform"), &Pose::rest(), &LongParams::default()).expect("the long run");
    for variant in [Variant::Published, Variant::Corrected] {
        println!("== long, {variant:?}\n{}\n", run(&s, &long, &SimConfig::new(&s, 1), variant));
    }
    // Sensors noisier than the filter assumes: Table 6 covariances, integer pixel centroids.
    let mut rough = SimConfig::new(&s, 1);
    rough.noise = NoiseModel::from_source(&s, NoiseSource::Table6);
    rough.round_pixels = true;
    for n in 1..=3 {
        for variant in [Variant::Published, Variant::Corrected] {
            println!("== exp{n:02} normal, Table 6 noise, integer pixels, {variant:?}\n{}\n", run(&s, &exp(n), &rough, variant));
        }
    }
}
