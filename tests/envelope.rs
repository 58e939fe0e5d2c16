//! The shipped ranges (`data/plan/ranges.toml`) are what the envelope (`data/envelope.toml`)
//! gives with the current setup and gate; the envelope and ranges files reject bad input.
//! Regenerate with `cargo run --release -- envelope`.

use std::path::Path;

use qekf::envelope::{self, Envelope, ENVELOPE, SHIPPED_RANGES};
use qekf::qmodel::plan::nu_bound;
use qekf::qmodel::{Buf, Ranges};
use qekf::setup::Setup;
use qekf_core::qformat::Rounding;

#[test]
fn shipped_ranges_are_what_the_envelope_gives() {
    let setup = Setup::vendored().unwrap();
    let env = Envelope::load(ENVELOPE).unwrap();
    let fresh = envelope::calibrate(&setup, &env, true).unwrap();
    let hint = "regenerate with `cargo run --release -- envelope`";
    let on_disk = std::fs::read_to_string(SHIPPED_RANGES).unwrap_or_else(|e| panic!("{SHIPPED_RANGES}: {e}; {hint}"));
    assert!(on_disk == envelope::ranges_to_toml(&fresh), "{SHIPPED_RANGES} differs from the envelope's calibration; {hint}");
    let shipped = Ranges::shipped().unwrap();
    assert_eq!(shipped, fresh, "the ranges file does not round-trip");
    // The envelope is calibrated with the gate on, and every P~_ii <= its limit (1, or 4^-bump)
    // on it.
    assert_eq!(shipped.gate, Some(setup.gate));
    for i in 0..qekf::N_STATE {
        let p = shipped.max_p_diag[i] / 4f64.powi(shipped.scaling.state_exp[i]);
        assert!(p <= shipped.scaling.p_limit(i) && shipped.scaling.p_limit(i) <= 1.0, "state {i}: max P~_ii = {p}");
    }
}

/// The nu~ format holds the gate's bound sqrt(tau S~_rr) on every row, so a saturated nu~ word
/// has NIS > tau: its group is rejected (and excluded).
#[test]
fn nu_format_holds_the_gate_bound() {
    let r = Ranges::shipped().unwrap();
    let th = r.gate.expect("calibrated with the gate");
    let bound = nu_bound(&th, &r.s_diag_max).expect("finite thresholds");
    assert_eq!(r.max_abs[&Buf::Nu], bound);
    for w in [24, 26, 32] {
        let plan = r.plan(w, Rounding::Nearest, qekf::qmodel::plan::DEFAULT_MARGIN_BITS).unwrap();
        let q = plan.formats[Buf::Nu as usize];
        let max = q.to_f64(q.max_raw());
        for g in qekf_core::gate::GROUPS {
            for row in g.rows() {
                let nis_of_saturated = max * max / r.s_diag_max[row];
                assert!(nis_of_saturated > th.for_kind(g.kind), "W = {w}, row {row}: a saturated nu~ ({max}) has NIS {nis_of_saturated}");
            }
        }
    }
}

#[test]
fn bad_envelopes_are_errors_naming_the_run() {
    let p = Path::new("/x/env.toml");
    let cases = [
        ("[[run]]\nname = \"a\"\nscenario = \"normal\"\npolicies = [\"reuse-last\"]\n", "needs a `truth`"),
        ("[[run]]\nname = \"a\"\nscenario = \"sideways\"\ntruth = \"t.csv\"\npolicies = [\"reuse-last\"]\n", "scenario `sideways`"),
        ("[[run]]\nname = \"a\"\ntrace = \"t.csv\"\npolicies = [\"always\"]\n", "policy `always`"),
        ("[[run]]\nname = \"a\"\ntrace = \"t.csv\"\npolicies = []\n", "`policies` is empty"),
        ("[[run]]\nname = \"a\"\ntrace = \"t.csv\"\nseeds = [1]\npolicies = [\"imu-only\"]\n", "takes no noise"),
        ("[[run]]\nname = \"a\"\ntrace = \"t.csv\"\npolicies = [\"imu-only\", \"imu-only\"]\n", "appears twice"),
        ("[[run]]\nname = \"a\"\ntrace = \"t.csv\"\ncolour = 1\npolicies = [\"imu-only\"]\n", "unknown field"),
        ("[[run]]\nname = \"a\"\ntrace = \"t.csv\"\noutliers = 0\npolicies = [\"imu-only\"]\n", "outliers must be at least 1"),
        ("", "missing field"),
        ("state_bump = [1]\n[[run]]\nname = \"a\"\ntrace = \"t.csv\"\npolicies = [\"imu-only\"]\n", "state_bump has 1 entries"),
        (
            &format!("state_bump = [-1{}]\n[[run]]\nname = \"a\"\ntrace = \"t.csv\"\npolicies = [\"imu-only\"]\n", ", 0".repeat(24)),
            "state_bump[0] = -1",
        ),
        (
            &format!("state_bump = [0, 9{}]\n[[run]]\nname = \"a\"\ntrace = \"t.csv\"\npolicies = [\"imu-only\"]\n", ", 0".repeat(23)),
            "state_bump[1] = 9",
        ),
    ];
    for (text, want) in cases {
        let e = Envelope::parse(p, text).unwrap_err().to_string();
        assert!(e.contains("/x/env.toml") && e.contains(want), "{text:?}: {e}");
    }
}

/// The ranges file's text with its `state_bump` line replaced.
fn with_bump(text: &str, entries: String) -> String {
    text.lines()
        .map(|l| if l.starts_with("state_bump") { format!("state_bump = [{}]\n", entries.trim_end_matches(", ")) } else { format!("{l}\n") })
        .collect()
}

#[test]
fn bad_ranges_files_are_errors() {
    let good = envelope::ranges_to_toml(&Ranges::shipped().unwrap());
    let p = Path::new("/x/ranges.toml");
    assert!(envelope::ranges_from_toml(p, &good).is_ok());
    let cases = [
        (good.replace("state_exp = [", "state_exp = [0, "), "state_exp has 26 entries"),
        (good.replace("\nL = ", "\nLL = "), "`LL` is not a buffer"),
        (good.replace("\nL = ", "\nL = -"), "must be finite and non-negative"),
        (good.replace("meas_exp = [", "meas_exp = [0, "), "meas_exp has 15 entries"),
        (good.replace("p_clamp = [", "p_clamp = [-1.0, "), "p_clamp"),
        (with_bump(&good, "0, ".repeat(26)), "state_bump has 26 entries"),
        (with_bump(&good, format!("-1{}", ", 0".repeat(24))), "state_bump[0] = -1"),
        // A clamp above the bumped state's limit 4^-bump.
        (with_bump(&good, format!("4{}", ", 0".repeat(24))), "p_clamp[0]"),
    ];
    for (text, want) in cases {
        let e = envelope::ranges_from_toml(p, &text).unwrap_err().to_string();
        assert!(e.contains("/x/ranges.toml") && e.contains(want), "{want}: {e}");
    }
}

/// A ranges file from before the measurement exponents, the clamp values, the extra state
/// exponents and H_cam still loads: no row scaling, clamp to 1, no bump, one format for H~.
#[test]
fn old_ranges_files_load_with_no_row_scaling() {
    let good = envelope::ranges_to_toml(&Ranges::shipped().unwrap());
    let old: String = good
        .lines()
        .filter(|l| !l.starts_with("meas_exp") && !l.starts_with("p_clamp") && !l.starts_with("state_bump") && !l.starts_with("H_cam"))
        .map(|l| format!("{l}\n"))
        .collect();
    let r = envelope::ranges_from_toml(Path::new("/x/old.toml"), &old).unwrap();
    assert_eq!(r.max_abs[&Buf::HCam], r.max_abs[&Buf::H], "H~'s camera rows take H's range");
    assert_eq!(r.scaling.meas_exp, [0; qekf::N_MEAS]);
    assert_eq!(r.scaling.p_clamp, [1.0; qekf::N_STATE]);
    assert_eq!(r.scaling.state_bump, [0; qekf::N_STATE]);
}

/// The measurement exponents scale the IMU's rows up to the camera's S~_rr (none down), and the
/// shipped envelope has outliers (so the steps after a rejection are calibrated).
#[test]
fn measurement_exponents_equalise_the_rows_and_the_envelope_has_outliers() {
    let r = Ranges::shipped().unwrap();
    let top = r.s_diag_max.iter().copied().fold(0.0f64, f64::max);
    for (row, (&k, &s)) in r.scaling.meas_exp.iter().zip(&r.s_diag_max).enumerate() {
        assert!(k <= 0, "row {row}: k = {k}");
        // Scaled by 2^-k: within a factor 4 of the largest row, never above it.
        assert!(s <= top && s > top / 4.0 / 1.0001, "row {row}: S~_rr max {s} against {top}");
    }
    assert!(r.scaling.meas_exp[..6].iter().all(|&k| k < 0), "the IMU rows are scaled up");
    // ... so H~'s IMU rows are far larger than the camera's, which have a format of their own.
    assert!(r.max_abs[&Buf::HCam] < r.max_abs[&Buf::H] / 32.0, "H_cam {} against H {}", r.max_abs[&Buf::HCam], r.max_abs[&Buf::H]);
    for (i, &c) in r.scaling.p_clamp.iter().enumerate() {
        let limit = r.scaling.p_limit(i);
        assert!(c > limit / 4.0 && c <= limit, "state {i}: p_clamp {c}, limit {limit}");
    }
    let env = Envelope::load(ENVELOPE).unwrap();
    assert!(env.runs.iter().any(|r| r.outliers.is_some()), "no outlier runs in the envelope");
}

/// `outliers = N` changes every N-th sample from OUTLIER_START + N - 1 on, in turn: a marker
/// 100 px off, markers 1 and 3 swapped, a gyro spike, an accelerometer spike.
#[test]
fn outliers_are_injected_in_turn() {
    let clean = qekf::trace::Trace::vendored().unwrap();
    let mut t = clean.clone();
    let n = 30;
    envelope::inject_outliers(&mut t, n);
    let at: Vec<usize> = (0..t.samples.len()).filter(|&i| t.samples[i] != clean.samples[i]).collect();
    let first = envelope::OUTLIER_START + n - 1;
    assert_eq!(at[0], first);
    assert!(at.windows(2).all(|w| w[1] - w[0] == n), "{at:?}");
    let (a, b, c, d) = (&t.samples[first], &t.samples[first + n], &t.samples[first + 2 * n], &t.samples[first + 3 * n]);
    assert_eq!(a.markers[0].unwrap().x - clean.samples[first].markers[0].unwrap().x, 100.0);
    assert_eq!((b.markers[0], b.markers[2]), (clean.samples[first + n].markers[2], clean.samples[first + n].markers[0]));
    assert_eq!(c.imu.unwrap().gyro.y - clean.samples[first + 2 * n].imu.unwrap().gyro.y, 1.5);
    assert_eq!(d.imu.unwrap().acc.x, 15.0);
}

/// The extra state exponents: the shipped ranges carry the envelope's `state_bump`, each bumped
/// state's exponent is its unbumped one plus the bump (P~_ii <= 4^-bump on the envelope), and
/// the bump narrows M: calibrated without it, M's largest magnitude is larger.
#[test]
fn state_bumps_narrow_m_at_p_s_cost() {
    let setup = Setup::vendored().unwrap();
    let env = Envelope::load(ENVELOPE).unwrap();
    let r = Ranges::shipped().unwrap();
    assert_eq!(r.scaling.state_bump, env.state_bump);
    assert!(env.state_bump.iter().any(|&b| b > 0), "the shipped envelope has no state_bump");
    let runs = env.runs(&setup, || {}).unwrap();
    let flat = envelope::calibrate_runs_bumped(&setup, &env, &runs, true, [0; qekf::N_STATE], || {}).unwrap();
    for i in 0..qekf::N_STATE {
        assert_eq!(r.scaling.state_exp[i], flat.scaling.state_exp[i] + env.state_bump[i], "state {i}");
        let p = r.max_p_diag[i] / 4f64.powi(r.scaling.state_exp[i]);
        assert!(p <= r.scaling.p_limit(i), "state {i}: max P~_ii = {p}");
    }
    assert!(r.max_abs[&Buf::M] < flat.max_abs[&Buf::M] / 1.5, "M: {} bumped, {} without", r.max_abs[&Buf::M], flat.max_abs[&Buf::M]);
    let (with, without) = (r.int_bits(Buf::M, 1), flat.int_bits(Buf::M, 1));
    assert!(with < without, "M's integer bits: {with} bumped, {without} without");
}

/// The bump search's score: the worse of the two ratios to the accuracy line, and infinite for
/// any run that saturated, failed an update, left the envelope or diverged.
#[test]
fn bump_score_is_the_worse_ratio_and_infinite_on_any_failure() {
    use qekf::sweep::{PoseErrors, SweepRow};
    let errors = PoseErrors { max_pos_mm: 0.05, rms_pos_mm: 0.01, max_att_deg: 0.02, rms_att_deg: 0.01, non_finite: false };
    let ok =
        SweepRow { word_bits: 26, errors, saturations: 0, cholesky_failures: 0, diverged: false, gate_rejections: 3, out_of_envelope: 0, runs: 2 };
    assert!((envelope::bump_score(&ok) - 2.0).abs() < 1e-12, "{}", envelope::bump_score(&ok));
    for bad in [
        SweepRow { saturations: 1, ..ok.clone() },
        SweepRow { cholesky_failures: 1, ..ok.clone() },
        SweepRow { out_of_envelope: 1, ..ok.clone() },
        SweepRow { diverged: true, ..ok.clone() },
        SweepRow { errors: PoseErrors { non_finite: true, ..errors }, ..ok.clone() },
    ] {
        assert_eq!(envelope::bump_score(&bad), f64::INFINITY, "{bad:?}");
    }
}

/// `qekf envelope --search-bump W` on a one-run envelope (the vendored trace, reuse-last): the
/// search starts from the file's `state_bump`, keeps every exponent in 0..=MAX_STATE_BUMP, only
/// accepts a step that lowers the score by BUMP_MIN_GAIN, and the score it returns is the score
/// of its result measured afresh (a calibration with those exponents, the sweep at W - 1..=W + 1).
#[test]
fn search_bump_returns_a_bump_and_its_own_score() {
    use qekf::qmodel::plan::MAX_STATE_BUMP;
    use qekf::sweep::{self, SetRun, SweepConfig};
    let setup = Setup::vendored().unwrap();
    let path = Path::new("data/search-test.toml");
    let env = Envelope::parse(path, "[[run]]\nname = \"vendored\"\ntrace = \"stewart/trace.csv\"\npolicies = [\"reuse-last\"]\n").unwrap();
    let runs = env.runs(&setup, || {}).unwrap();
    let w = 24;
    let mut lines = Vec::new();
    let (bump, score) = envelope::search_bump(&setup, &env, &runs, true, w, |l| lines.push(l.to_string())).unwrap();
    eprintln!("{}", lines.join("\n"));
    assert!(bump.iter().all(|b| (0..=MAX_STATE_BUMP).contains(b)), "{bump:?}");
    assert!(lines[0].starts_with(&format!("start {:?}", env.state_bump)), "{}", lines[0]);
    assert_eq!(lines.last().unwrap(), "no single bit lowers the score further");
    // One accepted step per exponent added, each lowering the score by at least the gain.
    let added: i32 = bump.iter().zip(&env.state_bump).map(|(b, s)| b - s).sum();
    assert_eq!(lines.len() as i32, added + 2, "{lines:?}");
    let scores: Vec<f64> =
        lines[..lines.len() - 1].iter().map(|l| l.split("score ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap()).collect();
    assert!(scores.windows(2).all(|p| p[1] <= p[0] * (1.0 - envelope::BUMP_MIN_GAIN) + 5e-4), "{scores:?}");
    // The returned score is the result's own.
    let ranges = envelope::calibrate_runs_bumped(&setup, &env, &runs, true, bump, || {}).unwrap();
    let set: Vec<SetRun> = runs.iter().map(|r| SetRun { label: &r.spec.label, trace: &r.trace, policy: r.spec.policy }).collect();
    let cfg = SweepConfig {
        variant: qekf::ekf::Variant::Published,
        policy: qekf::ekf::LossPolicy::ReuseLast,
        form: Default::default(),
        rounding: Rounding::Nearest,
        margin_bits: qekf::qmodel::plan::DEFAULT_MARGIN_BITS,
    };
    let (rows, _) = sweep::sweep_set(&setup, &set, &ranges, w - 1..=w + 1, &cfg, || {}).unwrap();
    let again = rows.iter().map(envelope::bump_score).sum::<f64>() / rows.len() as f64;
    assert!(score.is_finite() && (again - score).abs() <= 1e-12 * score.max(1.0), "{score} vs {again}");
}
