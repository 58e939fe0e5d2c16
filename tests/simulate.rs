//! The measurement simulator and the Table-7 evaluation: loader errors, exactness of the
//! simulated measurements, noise statistics, the scenarios, EKF convergence and recovery, the
//! command-line entry points.

use std::io::Cursor;
use std::path::Path;

use nalgebra::{SVector, Vector2, Vector3};

use qekf::cli::evaluate::EvaluateArgs;
use qekf::cli::simulate::SimulateArgs;
use qekf::ekf::model::{self, StateMat};
use qekf::ekf::{F64Published, Filter, LossPolicy, Variant};
use qekf::error::DataErrorKind;
use qekf::evaluate::{self, evaluate, Report};
use qekf::platform::{Platform, Pose};
use qekf::setup::Setup;
use qekf::simulate::{
    self, long_truth, project_markers, simulate, vendored_truth, write_trace, CameraNoise, LongParams, NoiseModel, NoiseSource, RateFrame, Scenario,
    SimConfig, Smoothing, Truth, TruthSample, MARKER_LOSS_WINDOWS,
};
use qekf::trace::{Trace, VENDORED_TRACE};

fn setup() -> Setup {
    Setup::vendored().unwrap()
}

fn exp(n: u32) -> Truth {
    Truth::load(vendored_truth(n)).unwrap()
}

fn filter(setup: &Setup, variant: Variant) -> Filter<F64Published> {
    Filter::new(setup.clone(), variant, LossPolicy::ReuseLast, F64Published::new(&StateMat::zeros()))
}

fn run(setup: &Setup, truth: &Truth, cfg: &SimConfig, variant: Variant) -> Report {
    let sim = simulate(setup, truth, cfg).unwrap();
    evaluate(filter(setup, variant), &sim.trace, &sim.truth).unwrap()
}

fn static_truth(n: usize, pose: &Pose) -> Truth {
    let rpy = pose.rpy();
    let samples = (0..n).map(|k| TruthSample { k: k as i64, p: pose.p, rpy }).collect();
    Truth { source: "static".into(), samples }
}

fn round_trip(trace: &Trace) -> Trace {
    let mut buf = Vec::new();
    write_trace(trace, &mut buf).unwrap();
    Trace::parse(Path::new("simulated.csv"), Cursor::new(buf)).unwrap()
}

// ---------------------------------------------------------------------------------- loaders

#[test]
fn vendored_truths_load() {
    for (n, len) in [(1, 300), (2, 325), (3, 300)] {
        let t = exp(n);
        assert_eq!(t.len(), len);
        assert_eq!(t.samples[0].k, 0);
        assert!((t.samples[0].p.z - 0.5558090092093487).abs() < 1e-15);
        // Written back and read again, a truth is unchanged (shortest round-trip floats).
        let mut buf = Vec::new();
        t.write(&mut buf).unwrap();
        let back = Truth::parse(&t.source, Cursor::new(buf)).unwrap();
        assert_eq!(back, t);
    }
}

#[test]
fn truth_errors_name_file_line_and_column() {
    let head = "k,p_x,p_y,p_z,roll,pitch,yaw\n";
    let ok = "0,0.7,0.5,0.55,0,0,0\n";
    let cases: [(String, usize, Option<&str>); 7] = [
        (format!("{head}{ok}1,0.7,abc,0.55,0,0,0\n"), 3, Some("p_y")),
        (format!("{head}{ok}1,0.7,0.5,0.55,0,0,NaN\n"), 3, Some("yaw")),
        (format!("{head}{ok}1,0.7,0.5,,0,0,0\n"), 3, Some("p_z")),
        (format!("{head}{ok}2,0.7,0.5,0.55,0,0,0\n"), 3, Some("k")),
        (format!("{head}{ok}1,0.7,0.5,0.55,0,0\n"), 3, Some("yaw")),
        (format!("{head}{ok}1,0.7,0.5,0.55,0,1.6,0\n"), 3, Some("pitch")),
        (format!("k,p_x,p_y,p_z,roll,yaw\n{ok}"), 1, Some("pitch")),
    ];
    for (text, line, col) in cases {
        let e = Truth::parse(Path::new("bad_truth.csv"), Cursor::new(text.clone())).unwrap_err();
        assert_eq!(e.location.file, Path::new("bad_truth.csv"));
        assert_eq!(e.location.line, Some(line), "{text}: {e}");
        assert_eq!(e.location.column.as_deref(), col, "{text}: {e}");
        let msg = e.to_string();
        assert!(msg.contains(&format!("bad_truth.csv:{line}")), "{msg}");
    }
    let e = Truth::parse(Path::new("x.csv"), Cursor::new(format!("{head}0,0,0,0,0,0,0,7\n"))).unwrap_err();
    assert!(matches!(e.kind, DataErrorKind::FieldCount { expected: 7, found: 8 }), "{e}");
    let e = Truth::parse(Path::new("x.csv"), Cursor::new(head.to_string())).unwrap_err();
    assert!(matches!(e.kind, DataErrorKind::Invalid(_)), "{e}");
    let e = Truth::load("/nonexistent/truth.csv").unwrap_err();
    assert!(matches!(e.kind, DataErrorKind::Io(_)), "{e}");
}

#[test]
fn trace_header_is_exactly_the_vendored_one() {
    let s = setup();
    let sim = simulate(&s, &exp(1), &SimConfig::new(&s, 1)).unwrap();
    let mut buf = Vec::new();
    write_trace(&sim.trace, &mut buf).unwrap();
    let ours = String::from_utf8(buf).unwrap();
    let vendored = std::fs::read_to_string(VENDORED_TRACE).unwrap();
    assert_eq!(ours.lines().next(), vendored.lines().next());
    assert_eq!(ours.lines().count(), 301);
    assert!(ours.lines().skip(1).all(|l| l.split(',').count() == 15));
}

// ---------------------------------------------------------------------------- exactness

#[test]
fn local_polynomial_fits_are_exact_for_cubics() {
    let ts = 1.2;
    let f = |t: f64| [0.3 - 0.2 * t + 0.05 * t * t - 0.001 * t * t * t, 2.0 + 0.5 * t];
    let x: Vec<[f64; 2]> = (0..40).map(|k| f(k as f64 * ts)).collect();
    let fits = simulate::local_poly_fit(&x, ts, &Smoothing::default());
    for (k, r) in fits.iter().enumerate() {
        let t = k as f64 * ts;
        let want = [f(t), [-0.2 + 0.1 * t - 0.003 * t * t, 0.5], [0.1 - 0.006 * t, 0.0]];
        for d in 0..3 {
            for s in 0..2 {
                assert!((r[d][s] - want[d][s]).abs() < 1e-9, "k {k} derivative {d} series {s}: {} vs {}", r[d][s], want[d][s]);
            }
        }
    }
}

/// With the noise off, the simulated measurements (after a CSV round trip) satisfy the filter's
/// measurement model exactly at the truth state: the filter's own innovation z - h(x_true) is 0
/// on the IMU rows and ~1e-13 on the camera rows (whose entries are ~1e2), for both variants.
#[test]
fn noise_off_measurements_satisfy_the_measurement_equations() {
    let s = setup();
    for n in [1, 2] {
        let sim = simulate(&s, &exp(n), &SimConfig::noiseless(&s)).unwrap();
        let trace = round_trip(&sim.trace);
        assert_eq!(trace.samples, sim.trace.samples, "CSV round trip must be exact");
        let mut worst = (0.0f64, 0.0f64);
        for (sample, x) in trace.samples.iter().zip(&sim.states) {
            let markers = sample.markers_complete().expect("all markers in view on the vendored truths");
            let imu = sample.imu.unwrap();
            for variant in [Variant::Published, Variant::Corrected] {
                let lin = model::linearise(x, &s, variant, Some(&markers));
                assert_eq!(lin.rows, 14);
                let mut z = SVector::<f64, 14>::zeros();
                z.fixed_rows_mut::<3>(0).copy_from(&imu.gyro);
                z.fixed_rows_mut::<3>(3).copy_from(&imu.acc);
                let innov = z - lin.h;
                worst.0 = worst.0.max(innov.fixed_rows::<6>(0).amax());
                worst.1 = worst.1.max(innov.fixed_rows::<8>(6).amax());
            }
            // The pixels are the projections of the markers.
            for (m, w) in markers.iter().zip(project_markers(&s, x)) {
                assert!((m - Vector2::new(w.x / w.z, w.y / w.z)).amax() < 1e-9);
            }
        }
        assert!(worst.0 <= 1e-12, "IMU innovation {:e}", worst.0);
        assert!(worst.1 <= 1e-9, "camera innovation {:e}", worst.1);
    }
}

/// The body-frame rates are what the state transition integrates: the quaternion rate the
/// transition applies, `Fw(w) q = (predict_state(x, 1) - x)[q]` (exactly linear in Ts), equals
/// the fitted truth rate q' with RateFrame::Body (to the fitting's rounding), and is off by
/// ~|attitude| |q'| with RateFrame::World (long run, attitude up to ~6 deg).
#[test]
fn body_rates_match_the_state_transition() {
    let s = setup();
    let truth = long_truth(&Platform::from_setup(&s.platform).unwrap(), &Pose::rest(), &LongParams::default()).unwrap();
    let sm = Smoothing::default();
    let mut qs: Vec<[f64; 4]> = Vec::new();
    for t in &truth.samples {
        let mut q = qekf::platform::quat_from_rpy(&t.rpy);
        if qs.last().is_some_and(|p: &[f64; 4]| p[0] * q[0] + p[1] * q[1] + p[2] * q[2] + p[3] * q[3] < 0.0) {
            q = -q;
        }
        qs.push([q[0], q[1], q[2], q[3]]);
    }
    let fits = simulate::local_poly_fit(&qs, s.filter.ts, &sm);
    let mismatch = |frame| {
        let states = simulate::truth_states(&truth, s.filter.ts, &sm, frame, &Vector3::zeros(), &Vector3::zeros());
        let (mut worst, mut scale) = (0.0f64, 0.0f64);
        for (x, f) in states.iter().zip(&fits) {
            let applied = (model::predict_state(x, 1.0) - x).fixed_rows::<4>(0).into_owned();
            let q = x.fixed_rows::<4>(0).into_owned();
            let qd = nalgebra::Vector4::from(f[1]);
            let tangential = qd - q * q.dot(&qd);
            worst = worst.max((applied - tangential).norm());
            scale = scale.max(tangential.norm());
        }
        worst / scale
    };
    let (body, world) = (mismatch(RateFrame::Body), mismatch(RateFrame::World));
    assert!(body < 2e-4, "body-frame rates: relative mismatch {body:e}");
    assert!(world > 100.0 * body, "world-frame rates: relative mismatch {world:e} (body {body:e})");
}

// ------------------------------------------------------------------------------- noise

/// The noise of `model` on a static truth: per channel the differences to the noise-free
/// simulation, 6 IMU rows then the 8 camera constraint rows `w_z (v - v0)`, `-w_z (u - u0)`.
fn noise_samples(s: &Setup, model: NoiseModel, n: usize, seed: u64) -> Vec<SVector<f64, 14>> {
    let truth = static_truth(n, &Pose::rest());
    let on = simulate(s, &truth, &SimConfig { noise: model, ..SimConfig::new(s, seed) }).unwrap();
    let off = simulate(s, &truth, &SimConfig::noiseless(s)).unwrap();
    on.trace
        .samples
        .iter()
        .zip(&off.trace.samples)
        .zip(&on.states)
        .map(|((a, b), x)| {
            let (ia, ib) = (a.imu.unwrap(), b.imu.unwrap());
            let w = project_markers(s, x);
            let mut d = SVector::<f64, 14>::zeros();
            d.fixed_rows_mut::<3>(0).copy_from(&(ia.gyro - ib.gyro));
            d.fixed_rows_mut::<3>(3).copy_from(&(ia.acc - ib.acc));
            for i in 0..4 {
                let (ma, mb) = (a.markers[i].unwrap(), b.markers[i].unwrap());
                d[6 + 2 * i] = w[i].z * (ma.y - mb.y);
                d[7 + 2 * i] = -w[i].z * (ma.x - mb.x);
            }
            d
        })
        .collect()
}

/// Sample mean and covariance against the requested ones, with 5-sigma sampling bounds for
/// Gaussian noise: |mean_i| <= 5 sqrt(var_i / N); |s_i^2 / var_i - 1| <= 5 sqrt(2 / (N - 1));
/// |corr_ij| <= 5 / sqrt(N). Each bound fails by chance with probability ~6e-7, so the 119
/// checks of one model together with probability < 1e-4 (and the seed is fixed).
fn check_statistics(d: &[SVector<f64, 14>], var: &SVector<f64, 14>, what: &str) {
    let n = d.len() as f64;
    let mean = d.iter().fold(SVector::<f64, 14>::zeros(), |a, x| a + x) / n;
    let mut cov = nalgebra::SMatrix::<f64, 14, 14>::zeros();
    for x in d {
        let c = x - mean;
        cov += c * c.transpose();
    }
    cov /= n - 1.0;
    for i in 0..14 {
        assert!(mean[i].abs() <= 5.0 * (var[i] / n).sqrt(), "{what}: channel {i} mean {:e} (var {:e})", mean[i], var[i]);
        let ratio = cov[(i, i)] / var[i];
        assert!((ratio - 1.0).abs() <= 5.0 * (2.0 / (n - 1.0)).sqrt(), "{what}: channel {i} variance ratio {ratio}");
        for j in 0..i {
            let corr = cov[(i, j)] / (cov[(i, i)] * cov[(j, j)]).sqrt();
            assert!(corr.abs() <= 5.0 / n.sqrt(), "{what}: channels {i},{j} correlation {corr}");
        }
    }
}

#[test]
fn simulated_noise_has_the_requested_mean_and_covariance() {
    let s = setup();
    let n = 20_000;
    // The setup's Qz, which the filter assumes, on every row.
    let d = noise_samples(&s, NoiseModel::from_setup(&s), n, 11);
    check_statistics(&d, &s.filter.qz_diag, "setup Qz");
    // Table 6 at half the standard deviation: a quarter of the variance.
    let mut m = NoiseModel::from_source(&s, NoiseSource::Table6);
    m.scale = 0.5;
    let d = noise_samples(&s, m, n, 12);
    let mut var = SVector::<f64, 14>::repeat(1e-3);
    var.fixed_rows_mut::<3>(0).copy_from(&(Vector3::new(0.7401, 0.697, 1.136) * 1e-3));
    var.fixed_rows_mut::<3>(3).copy_from(&Vector3::new(0.02793, 0.01708, 0.0465));
    check_statistics(&d, &(var * 0.25), "Table 6 x 0.5");
    // A fixed pixel sigma: the constraint rows get (w_z sigma)^2.
    m = NoiseModel::from_setup(&s);
    m.camera = CameraNoise::Pixel(0.3);
    let d = noise_samples(&s, m, n, 13);
    let x =
        simulate::truth_states(&static_truth(1, &Pose::rest()), 1.2, &Smoothing::default(), RateFrame::Body, &Vector3::zeros(), &Vector3::zeros());
    let w = project_markers(&s, &x[0]);
    let mut var = s.filter.qz_diag;
    for i in 0..4 {
        var[6 + 2 * i] = (w[i].z * 0.3).powi(2);
        var[7 + 2 * i] = (w[i].z * 0.3).powi(2);
    }
    check_statistics(&d, &var, "0.3 px");
}

#[test]
fn simulation_is_seeded_and_deterministic() {
    let s = setup();
    let truth = exp(1);
    let a = simulate(&s, &truth, &SimConfig::new(&s, 5)).unwrap();
    let b = simulate(&s, &truth, &SimConfig::new(&s, 5)).unwrap();
    let c = simulate(&s, &truth, &SimConfig::new(&s, 6)).unwrap();
    assert_eq!(a.trace.samples, b.trace.samples);
    assert_ne!(a.trace.samples, c.trace.samples);
    // The marker-loss scenario draws the same noise: outside its windows it equals `normal`.
    let lossy = SimConfig { losses: Scenario::MarkerLoss.loss_windows(), ..SimConfig::new(&s, 5) };
    let l = simulate(&s, &truth, &lossy).unwrap();
    for (x, y) in a.trace.samples.iter().zip(&l.trace.samples) {
        if !MARKER_LOSS_WINDOWS.iter().any(|w| w.contains(x.k)) {
            assert_eq!(x, y);
        }
    }
}

// --------------------------------------------------------------------------- scenarios

#[test]
fn marker_loss_scenario_loses_what_the_paper_loses() {
    let s = setup();
    let cfg = SimConfig { losses: Scenario::MarkerLoss.loss_windows(), ..SimConfig::new(&s, 1) };
    let trace = round_trip(&simulate(&s, &exp(1), &cfg).unwrap().trace);
    for smp in &trace.samples {
        let k = smp.k;
        let all = (73..77).contains(&k);
        let markers = all || (85..115).contains(&k) || (185..215).contains(&k);
        assert_eq!(smp.imu.is_none(), all, "k = {k}");
        assert_eq!(smp.markers.iter().all(|m| m.is_none()), markers, "k = {k}");
        assert_eq!(smp.markers.iter().all(|m| m.is_some()), !markers, "k = {k}");
    }
    assert_eq!(evaluate::loss_windows(&trace), MARKER_LOSS_WINDOWS.to_vec());
}

#[test]
fn markers_outside_the_image_are_lost() {
    let s = setup();
    let rest = Pose::rest();
    // 0.25 m along x: marker 3 (x = 0.601) projects to u ~ 830 > 640; marker 1 stays in view.
    let shifted = Pose { p: rest.p + Vector3::new(0.25, 0.0, 0.0), q: rest.q };
    let sim = simulate(&s, &static_truth(3, &shifted), &SimConfig::noiseless(&s)).unwrap();
    let trace = round_trip(&sim.trace);
    for smp in &trace.samples {
        assert!(smp.markers[0].is_some());
        assert!(smp.markers[2].is_none());
        assert!(smp.imu.is_some());
    }
    let mut buf = Vec::new();
    write_trace(&sim.trace, &mut buf).unwrap();
    let line = String::from_utf8(buf).unwrap().lines().nth(1).unwrap().to_string();
    let fields: Vec<&str> = line.split(',').collect();
    assert_eq!((fields[11], fields[12]), ("-1", "-1"), "{line}");
    // Markers behind the camera are lost too.
    let below = Pose { p: Vector3::new(0.7, 0.5, -0.2), q: rest.q };
    let sim = simulate(&s, &static_truth(2, &below), &SimConfig::noiseless(&s)).unwrap();
    assert!(sim.trace.samples.iter().all(|x| x.markers.iter().all(Option::is_none)));
}

#[test]
fn long_scenario_is_a_sinusoidal_leg_run_in_view() {
    let s = setup();
    let platform = Platform::from_setup(&s.platform).unwrap();
    let params = LongParams::default();
    let truth = long_truth(&platform, &Pose::rest(), &params).unwrap();
    assert_eq!(truth.len(), 600);
    // Every leg keeps changing direction: count the sign changes of its length increments.
    let legs: Vec<[f64; 6]> = truth.samples.iter().map(|t| platform.inverse(&t.pose()).unwrap()).collect();
    for i in 0..6 {
        let d: Vec<f64> = legs.windows(2).map(|w| w[1][i] - w[0][i]).filter(|d| d.abs() > 1e-7).collect();
        let turns = d.windows(2).filter(|w| w[0] * w[1] < 0.0).count();
        assert!(turns >= 10, "leg {i} turns {turns} times");
        let stroke = legs.iter().map(|l| l[i]).fold(f64::NEG_INFINITY, f64::max) - legs.iter().map(|l| l[i]).fold(f64::INFINITY, f64::min);
        assert!((stroke - 2.0 * params.amplitude).abs() < 1e-4, "leg {i} stroke {stroke}");
    }
    let sim = simulate(&s, &truth, &SimConfig::noiseless(&s)).unwrap();
    assert!(sim.trace.samples.iter().all(|x| x.markers_complete().is_some()), "markers must stay in view");
    let r = evaluate(filter(&s, Variant::Corrected), &sim.trace, &sim.truth).unwrap();
    assert!(r.max_position_mm() < 0.1 && r.max_attitude_deg() < 0.01, "{r}");
}

// ------------------------------------------------------------------- filter on the truths

/// Noise off, the filter (F64Published, both variants) converges to the vendored exp01 truth:
/// after the 30 calibration samples every error is below 0.05 mm and 0.005 deg (observed:
/// 0.009 mm, 0.001 deg). With the setup's noise (seed 1): below 2 mm and 0.25 deg (observed
/// 0.85 mm, 0.10 deg), with |mean| below 0.2 mm and 0.03 deg.
#[test]
fn ekf_converges_to_the_exp01_truth() {
    let s = setup();
    let truth = exp(1);
    for variant in [Variant::Published, Variant::Corrected] {
        let r = run(&s, &truth, &SimConfig::noiseless(&s), variant);
        assert_eq!(r.used, 270);
        assert_eq!(r.stats.failures, 0);
        assert!(r.max_position_mm() < 0.05 && r.max_attitude_deg() < 0.005, "{r}");
        // Before calibration the filter starts from x0, 1.7 mm and 0.8 deg off.
        assert!(r.rows[0].position_error > 1.0, "{r}");
        let r = run(&s, &truth, &SimConfig::new(&s, 1), variant);
        assert!(r.max_position_mm() < 2.0 && r.max_attitude_deg() < 0.25, "{r}");
        assert!(r.axes[..3].iter().all(|a| a.mean.abs() < 0.2) && r.axes[3..].iter().all(|a| a.mean.abs() < 0.03), "{r}");
    }
}

/// Marker loss (Exp. 2 windows on the exp01 truth, the setup's noise, LossPolicy::ReuseLast):
/// the error grows while the filter reuses stale markers, and once the data is back the
/// filter is within 2x its steady-state error after at most 3 samples for seed 1 (observed
/// 1, 2, 2) and at most 6 for each of seeds 1..=10.
#[test]
fn marker_loss_recovers_within_the_stated_samples() {
    let s = setup();
    let truth = exp(1);
    for seed in 1..=10 {
        let cfg = SimConfig { losses: Scenario::MarkerLoss.loss_windows(), ..SimConfig::new(&s, seed) };
        let r = run(&s, &truth, &cfg, Variant::Published);
        assert_eq!(r.recoveries.len(), 3, "{r}");
        let bound = if seed == 1 { 3 } else { 6 };
        for rec in &r.recoveries {
            let n = rec.samples.unwrap_or_else(|| panic!("seed {seed}: no recovery\n{r}"));
            assert!(n <= bound, "seed {seed}: {n} samples\n{r}");
        }
        // The 30-sample marker losses do hurt (stale markers): the peak is far above steady state.
        assert!(r.recoveries[1].peak_position_mm > 5.0 * r.steady_position_mm, "{r}");
    }
}

#[test]
fn evaluation_rejects_a_truth_that_does_not_cover_the_trace() {
    let s = setup();
    let sim = simulate(&s, &exp(1), &SimConfig::noiseless(&s)).unwrap();
    let mut short = sim.truth.clone();
    short.samples.truncate(200);
    let e = evaluate(filter(&s, Variant::Published), &sim.trace, &short).unwrap_err();
    assert!(matches!(e, evaluate::EvalError::TruthMissing { k: 200, .. }), "{e}");
}

// ------------------------------------------------------------------------ command line

#[derive(clap::Parser)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The wiring the `qekf` binary uses.
#[derive(clap::Subcommand)]
enum Command {
    Simulate(SimulateArgs),
    Evaluate(EvaluateArgs),
}

fn cli(args: &[&str]) -> anyhow::Result<()> {
    use clap::Parser;
    match Cli::try_parse_from(std::iter::once("qekf").chain(args.iter().copied()))?.command {
        Command::Simulate(a) => qekf::cli::simulate::run(&a),
        Command::Evaluate(a) => qekf::cli::evaluate::run(&a),
    }
}

#[test]
fn simulate_and_evaluate_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = |f: &str| dir.path().join(f).to_str().unwrap().to_string();
    let truth = vendored_truth(1).to_str().unwrap().to_string();
    cli(&["simulate", "--truth", &truth, "--scenario", "marker-loss", "--seed", "3", "--out", &p("t.csv"), "--truth-out", &p("truth.csv")]).unwrap();
    let trace = Trace::load(p("t.csv")).unwrap();
    assert_eq!(trace.len(), 300);
    assert_eq!(Truth::load(p("truth.csv")).unwrap().samples, exp(1).samples);
    cli(&[
        "evaluate",
        "--trace",
        &p("t.csv"),
        "--truth",
        &p("truth.csv"),
        "--variant",
        "corrected",
        "--plot-dir",
        &p("plots"),
        "--errors-out",
        &p("e.csv"),
    ])
    .unwrap();
    for svg in ["pose.svg", "error.svg"] {
        let text = std::fs::read_to_string(dir.path().join("plots").join(svg)).unwrap();
        assert!(text.contains("<svg") && text.contains("<polyline"), "{svg}");
    }
    assert_eq!(std::fs::read_to_string(p("e.csv")).unwrap().lines().count(), 301);
    // The long scenario needs no truth; noise off works; bad arguments are errors, not panics.
    cli(&["simulate", "--scenario", "long", "--long-samples", "80", "--noise-scale", "0", "--out", &p("l.csv"), "--truth-out", &p("lt.csv")])
        .unwrap();
    assert_eq!(Trace::load(p("l.csv")).unwrap().len(), 80);
    assert!(cli(&["simulate", "--scenario", "normal", "--out", &p("x.csv")]).is_err());
    assert!(cli(&["simulate", "--truth", &truth, "--noise-scale", "-1", "--out", &p("x.csv")]).is_err());
    assert!(cli(&["simulate", "--truth", "/nonexistent.csv", "--out", &p("x.csv")]).is_err());
    assert!(cli(&["evaluate", "--trace", &p("l.csv"), "--truth", &truth]).is_ok());
    assert!(cli(&["evaluate", "--trace", &p("t.csv"), "--truth", &p("lt.csv")]).is_err(), "80-sample truth for a 300-sample trace");
}
