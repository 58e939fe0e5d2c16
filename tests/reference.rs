//! The f64 `published` filter reproduces the published C implementation on the real trace.

use qekf::ekf::{self, model::StateMat, CovarianceEngine, F64Published, Filter, LossPolicy, Variant};
use qekf::output::{self, REFERENCE_TOLERANCE};
use qekf::setup::Setup;
use qekf::trace::Trace;

fn published_replay() -> (ekf::Replay, Filter<F64Published>) {
    let mut f = Filter::new(Setup::vendored().unwrap(), Variant::Published, LossPolicy::ReuseLast, F64Published::new(&StateMat::zeros()));
    let r = ekf::replay(&mut f, &Trace::vendored().unwrap(), |_| {});
    (r, f)
}

#[test]
fn published_matches_reference_states_at_every_step() {
    let (r, _) = published_replay();
    let reference = output::read_states(output::VENDORED_REFERENCE).unwrap();
    assert_eq!(r.rows.len(), 255);
    assert_eq!(reference.len(), 255);
    let tol = REFERENCE_TOLERANCE;
    for (ours, theirs) in r.rows.iter().zip(&reference) {
        assert_eq!(ours.k, theirs.k);
        for i in 0..25 {
            for (name, a, b) in [("x", ours.x[i], theirs.x[i]), ("P", ours.p_diag[i], theirs.p_diag[i])] {
                let bound = (tol.rel * b.abs()).max(tol.abs);
                assert!((a - b).abs() <= bound, "k = {}, {name}{i}: {a:e} vs reference {b:e} (bound {bound:e})", ours.k);
            }
        }
    }
    assert_eq!(r.stats.failures, 0);
}

#[test]
fn corrected_variant_differs_from_published_but_stays_close() {
    // The gyro-row fix changes the filter (so the variant switch is live) without wrecking it.
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    let mut f = Filter::new(setup, Variant::Corrected, LossPolicy::ReuseLast, F64Published::new(&StateMat::zeros()));
    let corrected = ekf::replay(&mut f, &trace, |_| {});
    let (published, _) = published_replay();
    let (mut max_dp, mut max_da) = (0.0f64, 0.0f64);
    for (a, b) in corrected.rows.iter().zip(&published.rows) {
        let (dp, da) = ekf::filter::pose_deviation(&a.x, &b.x);
        max_dp = max_dp.max(dp);
        max_da = max_da.max(da);
    }
    assert!(max_dp > 1e-6 || max_da > 1e-6, "variants give identical poses");
    assert!(max_dp < 50.0 && max_da < 5.0, "corrected variant far from published: {max_dp} mm, {max_da} deg");
}

#[test]
fn states_csv_round_trips_with_the_reference_header() {
    let (r, _) = published_replay();
    let mut buf = Vec::new();
    output::write_states(&mut buf, &r.rows).unwrap();
    let text = String::from_utf8(buf).unwrap();
    let reference_header = std::fs::read_to_string(output::VENDORED_REFERENCE).unwrap().lines().next().unwrap().to_string();
    assert_eq!(text.lines().next().unwrap(), reference_header);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("states.csv");
    std::fs::write(&path, &text).unwrap();
    let back = output::read_states(&path).unwrap();
    assert_eq!(back, r.rows, "shortest round-trip float formatting must read back bit-exact");
}

#[test]
fn published_update_leaves_p_nearly_symmetric_on_the_trace() {
    let (_, f) = published_replay();
    let p = f.engine.covariance();
    let asym = (p - p.transpose()).abs().max() / p.abs().max();
    eprintln!("published P asymmetry after the trace: {asym:e}");
    assert!(asym < 1e-6, "asymmetry {asym:e}");
}
