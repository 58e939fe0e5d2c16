//! The operating envelope the shipped scaling plan is calibrated over, and the checked-in ranges
//! it gives (`data/plan/ranges.toml`, the default of every engine and command).
//!
//! An envelope file (`data/envelope.toml`; the held-out validation set `data/validation.toml`
//! has the same format) lists runs: the vendored trace, or simulated scenarios of
//! [`crate::simulate`] (a truth, a scenario, noise sources, seeds, pixel rounding), each replayed
//! under one or more loss policies. [`Envelope::runs`] generates them deterministically;
//! [`calibrate`] derives [`Ranges`] over all of them ([`Ranges::calibrate_runs`], the gate on).
//! `qekf envelope` writes the ranges file, and `tests/envelope.rs` fails when the checked-in file
//! is not what the envelope (with the current setup and gate thresholds) gives.
//!
//! ```toml
//! [[run]]
//! name = "exp02-marker-loss"
//! truth = "stewart/experiments/exp02_truth.csv"   # relative to this file; omit for `long`
//! scenario = "marker-loss"                         # normal | marker-loss | long
//! noise = ["setup", "table6", "table8"]
//! seeds = [1, 2, 3]
//! round_pixels = false
//! policies = ["reuse-last"]                        # reuse-last | imu-only
//! ```
//! or `trace = "stewart/trace.csv"` (a recorded trace: no noise, seeds or scenario) with its
//! policies. `long_samples` sets the length of a `long` run. `outliers = N` (either kind of
//! run) puts an outlier into every N-th sample ([`inject_outliers`]: a marker 100 px off, two
//! markers swapped, a gyro spike, an accelerometer spike, in turn), so that the ranges hold the
//! steps after a rejection by the innovation gate.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::ekf::LossPolicy;
use crate::platform::{Platform, Pose};
use crate::qmodel::plan::{CalRun, Ranges, Scaling, MAX_STATE_BUMP};
use crate::qmodel::Buf;
use crate::setup::Setup;
use crate::simulate::{self, LongParams, NoiseModel, NoiseSource, Scenario, SimConfig, Truth};
use crate::trace::Trace;
use crate::{N_MEAS, N_STATE};

/// The shipped envelope.
pub const ENVELOPE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/envelope.toml");
/// The held-out validation set (runs the envelope does not have).
pub const VALIDATION: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/validation.toml");
/// The checked-in ranges of the shipped envelope.
pub const SHIPPED_RANGES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/plan/ranges.toml");

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEnvelope {
    /// The plan's extra state exponents (absent: none), [`crate::qmodel::plan::Scaling::state_bump`].
    state_bump: Option<Vec<i32>>,
    run: Vec<RawRun>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRun {
    name: String,
    trace: Option<String>,
    truth: Option<String>,
    scenario: Option<String>,
    noise: Option<Vec<String>>,
    seeds: Option<Vec<u64>>,
    round_pixels: Option<bool>,
    long_samples: Option<usize>,
    outliers: Option<usize>,
    policies: Vec<String>,
}

/// Where a run's trace comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum Source {
    /// A recorded trace file.
    Trace(PathBuf),
    /// A simulated scenario on a truth (`None`: the generated long run from the rest pose).
    Simulated { truth: Option<PathBuf>, scenario: Scenario, noise: NoiseSource, seed: u64, round_pixels: bool, long_samples: usize },
}

/// One run of an envelope: a trace under a loss policy.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// `name/noise/seed/policy`: unique within a file.
    pub label: String,
    pub source: Source,
    pub policy: LossPolicy,
    /// An outlier every this many samples ([`inject_outliers`]).
    pub outliers: Option<usize>,
}

impl RunSpec {
    /// What identifies the run's trace (runs under two policies share it).
    fn trace_key(&self) -> String {
        format!("{:?} {:?}", self.source, self.outliers)
    }
}

/// The first sample [`inject_outliers`] may change (the filter's start-up is left alone).
pub const OUTLIER_START: usize = 20;

/// Puts an outlier into samples `OUTLIER_START + period - 1`, then every `period` samples, in
/// turn: marker 1 moved 100 px in u, markers 1 and 3 swapped, the gyro's y rate +1.5 rad/s, the
/// accelerometer's x reading 15 m/s^2 (the largest the packets' +-2 g range holds). A sample
/// without the sensor in question is left as it is. Deterministic.
pub fn inject_outliers(trace: &mut Trace, period: usize) {
    let period = period.max(1);
    for (n, i) in (OUTLIER_START + period - 1..trace.samples.len()).step_by(period).enumerate() {
        let s = &mut trace.samples[i];
        match n % 4 {
            0 => {
                if let Some(m) = s.markers[0].as_mut() {
                    m.x += 100.0;
                }
            }
            1 => s.markers.swap(0, 2),
            2 => {
                if let Some(imu) = s.imu.as_mut() {
                    imu.gyro.y += 1.5;
                }
            }
            _ => {
                if let Some(imu) = s.imu.as_mut() {
                    imu.acc.x = 15.0;
                }
            }
        }
    }
}

/// A loaded envelope (or validation set).
#[derive(Debug, Clone, PartialEq)]
pub struct Envelope {
    pub path: PathBuf,
    /// The file's text (its digest goes into the ranges file).
    pub text: String,
    pub runs: Vec<RunSpec>,
    /// The plan's extra state exponents ([`crate::qmodel::plan::Scaling::state_bump`]).
    pub state_bump: [i32; N_STATE],
}

/// A generated run.
#[derive(Debug, Clone)]
pub struct EnvRun {
    pub spec: RunSpec,
    pub trace: Trace,
}

fn parse_enum<T: ValueEnum>(path: &Path, run: &str, what: &str, s: &str) -> Result<T> {
    T::from_str(s, true).map_err(|_| {
        let names: Vec<String> = T::value_variants().iter().filter_map(|v| v.to_possible_value().map(|p| p.get_name().to_string())).collect();
        anyhow::anyhow!("{}: run `{run}`: {what} `{s}` is not one of {}", path.display(), names.join(", "))
    })
}

impl Envelope {
    /// Loads an envelope file; errors name the file, the run and the field.
    pub fn load(path: impl AsRef<Path>) -> Result<Envelope> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        Envelope::parse(path, &text)
    }

    /// Parses an envelope's text; `path` names it in errors and anchors relative paths.
    pub fn parse(path: &Path, text: &str) -> Result<Envelope> {
        let raw: RawEnvelope = toml::from_str(text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        let mut runs = Vec::new();
        for r in &raw.run {
            let name = &r.name;
            if r.policies.is_empty() {
                bail!("{}: run `{name}`: `policies` is empty", path.display());
            }
            let policies = r.policies.iter().map(|p| parse_enum::<LossPolicy>(path, name, "policy", p)).collect::<Result<Vec<_>>>()?;
            let outliers = r.outliers;
            if outliers == Some(0) {
                bail!("{}: run `{name}`: outliers must be at least 1 (a period in samples)", path.display());
            }
            let tag = outliers.map_or_else(String::new, |n| format!("/outliers {n}"));
            match (&r.trace, &r.truth, &r.scenario) {
                (Some(t), None, None) => {
                    if r.noise.is_some() || r.seeds.is_some() || r.round_pixels.is_some() || r.long_samples.is_some() {
                        bail!("{}: run `{name}`: a recorded trace takes no noise, seeds, round_pixels or long_samples", path.display());
                    }
                    for &policy in &policies {
                        runs.push(RunSpec {
                            label: format!("{name}{tag}/{}", policy_name(policy)),
                            source: Source::Trace(dir.join(t)),
                            policy,
                            outliers,
                        });
                    }
                }
                (None, truth, Some(sc)) => {
                    let scenario = parse_enum::<Scenario>(path, name, "scenario", sc)?;
                    if truth.is_none() && scenario != Scenario::Long {
                        bail!("{}: run `{name}`: the {sc} scenario needs a `truth`", path.display());
                    }
                    let noise = r.noise.clone().unwrap_or_else(|| vec!["setup".into()]);
                    let noise = noise.iter().map(|n| parse_enum::<NoiseSource>(path, name, "noise", n)).collect::<Result<Vec<_>>>()?;
                    let seeds = r.seeds.clone().unwrap_or_else(|| vec![1]);
                    if seeds.is_empty() || noise.is_empty() {
                        bail!("{}: run `{name}`: `seeds` and `noise` must not be empty", path.display());
                    }
                    let long_samples = r.long_samples.unwrap_or(LongParams::default().samples);
                    if long_samples < 2 {
                        bail!("{}: run `{name}`: long_samples must be at least 2", path.display());
                    }
                    for &n in &noise {
                        for &seed in &seeds {
                            for &policy in &policies {
                                let source = Source::Simulated {
                                    truth: truth.as_ref().map(|t| dir.join(t)),
                                    scenario,
                                    noise: n,
                                    seed,
                                    round_pixels: r.round_pixels.unwrap_or(false),
                                    long_samples,
                                };
                                runs.push(RunSpec {
                                    label: format!("{name}/{}/seed {seed}{tag}/{}", noise_name(n), policy_name(policy)),
                                    source,
                                    policy,
                                    outliers,
                                });
                            }
                        }
                    }
                }
                _ => bail!("{}: run `{name}`: give either `trace`, or `scenario` (with `truth` unless it is `long`)", path.display()),
            }
        }
        if runs.is_empty() {
            bail!("{}: no runs", path.display());
        }
        let mut seen = std::collections::BTreeSet::new();
        for r in &runs {
            if !seen.insert(r.label.clone()) {
                bail!("{}: run `{}` appears twice", path.display(), r.label);
            }
        }
        let state_bump: [i32; N_STATE] = match &raw.state_bump {
            None => [0; N_STATE],
            Some(v) => {
                v.as_slice().try_into().map_err(|_| anyhow::anyhow!("{}: state_bump has {} entries, expected {N_STATE}", path.display(), v.len()))?
            }
        };
        if let Some(i) = (0..N_STATE).find(|&i| !(0..=MAX_STATE_BUMP).contains(&state_bump[i])) {
            bail!("{}: state_bump[{i}] = {}: must be in 0..={MAX_STATE_BUMP}", path.display(), state_bump[i]);
        }
        Ok(Envelope { path: path.to_path_buf(), text: text.to_string(), runs, state_bump })
    }

    /// Generates every run's trace (in parallel, deterministically); `progress` once per run.
    pub fn runs(&self, setup: &Setup, progress: impl Fn() + Sync) -> Result<Vec<EnvRun>> {
        // Each distinct trace is made once (a run under two policies shares it).
        let mut traces: BTreeMap<String, Trace> = BTreeMap::new();
        let keys: Vec<(String, &RunSpec)> = self.runs.iter().map(|r| (r.trace_key(), r)).collect();
        let mut unique: Vec<(String, &RunSpec)> = Vec::new();
        for (k, s) in &keys {
            if !unique.iter().any(|(u, _)| u == k) {
                unique.push((k.clone(), s));
            }
        }
        let made = unique
            .par_iter()
            .map(|(k, s)| {
                let t = make_trace(setup, &s.source).map(|mut t| {
                    if let Some(n) = s.outliers {
                        inject_outliers(&mut t, n);
                    }
                    t
                });
                progress();
                t.map(|t| (k.clone(), t))
            })
            .collect::<Result<Vec<_>>>()?;
        traces.extend(made);
        Ok(self.runs.iter().zip(&keys).map(|(spec, (k, _))| EnvRun { spec: spec.clone(), trace: traces[k].clone() }).collect())
    }

    /// Number of distinct traces [`Envelope::runs`] makes.
    pub fn distinct_traces(&self) -> usize {
        let mut v: Vec<String> = self.runs.iter().map(|r| r.trace_key()).collect();
        v.sort();
        v.dedup();
        v.len()
    }

    /// FNV-1a 64 of the envelope's text, the setup's and the gate thresholds: what the ranges
    /// were calibrated from.
    pub fn digest(&self, setup: &Setup) -> String {
        let setup_text = std::fs::read_to_string(&setup.source).unwrap_or_default();
        let g = setup.gate;
        let all = format!("{}\n--\n{}\n--\n{:?} {:?} {:?}", self.text, setup_text, g.gyro, g.acc, g.marker);
        format!("{:016x}", qekf_sim::fnv1a(all.bytes()))
    }
}

fn policy_name(p: LossPolicy) -> String {
    p.to_possible_value().map_or_else(|| format!("{p:?}"), |v| v.get_name().to_string())
}

fn noise_name(n: NoiseSource) -> String {
    n.to_possible_value().map_or_else(|| format!("{n:?}"), |v| v.get_name().to_string())
}

/// The trace of one source.
pub fn make_trace(setup: &Setup, source: &Source) -> Result<Trace> {
    match source {
        Source::Trace(p) => Ok(Trace::load(p)?),
        Source::Simulated { truth, scenario, noise, seed, round_pixels, long_samples } => {
            let truth = match (scenario, truth) {
                (Scenario::Long, t) => {
                    let rest = match t {
                        Some(p) => Truth::load(p)?.samples[0].pose(),
                        None => Pose::rest(),
                    };
                    let platform = Platform::from_setup(&setup.platform)?;
                    simulate::long_truth(&platform, &rest, &LongParams { samples: *long_samples, ..LongParams::default() })?
                }
                (_, Some(p)) => Truth::load(p)?,
                (s, None) => bail!("the {s:?} scenario needs a truth"),
            };
            let noise: NoiseModel = NoiseModel::from_source(setup, *noise);
            let cfg = SimConfig { noise, round_pixels: *round_pixels, losses: scenario.loss_windows(), ..SimConfig::new(setup, *seed) };
            Ok(simulate::simulate(setup, &truth, &cfg)?.trace)
        }
    }
}

/// Calibrates [`Ranges`] over the envelope's runs (the setup's gate, whitened rows);
/// `progress` is called once per replay (3 per run).
pub fn calibrate_runs(setup: &Setup, env: &Envelope, runs: &[EnvRun], whiten: bool, progress: impl Fn() + Sync) -> Result<Ranges> {
    calibrate_runs_bumped(setup, env, runs, whiten, env.state_bump, progress)
}

/// [`calibrate_runs`] with other extra state exponents than the envelope's (the search of
/// `qekf envelope --search-bump`).
pub fn calibrate_runs_bumped(
    setup: &Setup,
    env: &Envelope,
    runs: &[EnvRun],
    whiten: bool,
    bump: [i32; N_STATE],
    progress: impl Fn() + Sync,
) -> Result<Ranges> {
    let cal: Vec<CalRun> = runs.iter().map(|r| CalRun { trace: &r.trace, policy: r.spec.policy }).collect();
    let r =
        Ranges::calibrate_runs(setup, &cal, Some(setup.gate), whiten, bump, progress).map_err(|e| anyhow::anyhow!("{}: {e}", env.path.display()))?;
    Ok(Ranges { source: format!("envelope {} ({} runs, digest {})", file_name(&env.path), runs.len(), env.digest(setup)), ..r })
}

/// Generates the envelope's runs and calibrates over them.
pub fn calibrate(setup: &Setup, env: &Envelope, whiten: bool) -> Result<Ranges> {
    let runs = env.runs(setup, || {})?;
    calibrate_runs(setup, env, &runs, whiten, || {})
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// The ranges file (`data/plan/ranges.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RangesFile {
    /// What the ranges came from (the envelope, its run count and digest).
    source: String,
    whiten: bool,
    /// The gate thresholds of the calibration (absent: gate off).
    gate: Option<[f64; 3]>,
    /// D = diag(2^state_exp).
    state_exp: Vec<i32>,
    /// Measurement row r scaled by 2^-meas_exp[r] after the whitening (absent: all 0, the
    /// ranges files before the measurement exponents).
    #[serde(default = "no_meas_exp")]
    meas_exp: Vec<i32>,
    /// The largest P_ii (unscaled) over the envelope.
    max_p_diag: Vec<f64>,
    /// The clamp value of P~_ii past the envelope (absent: 1).
    #[serde(default = "no_clamp")]
    p_clamp: Vec<f64>,
    /// The plan's extra state exponents, part of state_exp (absent: none).
    #[serde(default = "no_bump")]
    state_bump: Vec<i32>,
    /// The largest S~_rr per measurement row over the envelope.
    s_diag_max: Vec<f64>,
    /// The largest magnitude of every buffer (after the structural bounds), by buffer name.
    max_abs: BTreeMap<String, f64>,
}

fn no_meas_exp() -> Vec<i32> {
    vec![0; N_MEAS]
}

fn no_clamp() -> Vec<f64> {
    vec![1.0; N_STATE]
}

fn no_bump() -> Vec<i32> {
    vec![0; N_STATE]
}

/// The ranges as the text of a ranges file.
pub fn ranges_to_toml(r: &Ranges) -> String {
    let file = RangesFile {
        source: r.source.clone(),
        whiten: r.scaling.whiten,
        gate: r.gate.map(|g| [g.gyro, g.acc, g.marker]),
        state_exp: r.scaling.state_exp.to_vec(),
        meas_exp: r.scaling.meas_exp.to_vec(),
        max_p_diag: r.max_p_diag.to_vec(),
        p_clamp: r.scaling.p_clamp.to_vec(),
        state_bump: r.scaling.state_bump.to_vec(),
        s_diag_max: r.s_diag_max.to_vec(),
        max_abs: r.max_abs.iter().map(|(b, v)| (b.name().to_string(), *v)).collect(),
    };
    let body = toml::to_string(&file).expect("the ranges serialise");
    format!(
        "# The shipped scaling ranges: written by `qekf envelope` (src/envelope.rs) from data/envelope.toml.\n# Do not edit: tests/envelope.rs recalibrates and fails if this file differs.\n{body}"
    )
}

/// Parses a ranges file; `path` names it in errors.
pub fn ranges_from_toml(path: &Path, text: &str) -> Result<Ranges> {
    let f: RangesFile = toml::from_str(text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let bad = |what: &str| anyhow::anyhow!("{}: {what}", path.display());
    let state_exp: [i32; N_STATE] =
        f.state_exp.as_slice().try_into().map_err(|_| bad(&format!("state_exp has {} entries, expected {N_STATE}", f.state_exp.len())))?;
    let meas_exp: [i32; N_MEAS] =
        f.meas_exp.as_slice().try_into().map_err(|_| bad(&format!("meas_exp has {} entries, expected {N_MEAS}", f.meas_exp.len())))?;
    let p_clamp: [f64; N_STATE] =
        f.p_clamp.as_slice().try_into().map_err(|_| bad(&format!("p_clamp has {} entries, expected {N_STATE}", f.p_clamp.len())))?;
    let state_bump: [i32; N_STATE] =
        f.state_bump.as_slice().try_into().map_err(|_| bad(&format!("state_bump has {} entries, expected {N_STATE}", f.state_bump.len())))?;
    if let Some(i) = (0..N_STATE).find(|&i| !(0..=MAX_STATE_BUMP).contains(&state_bump[i])) {
        return Err(bad(&format!("state_bump[{i}] = {}: must be in 0..={MAX_STATE_BUMP}", state_bump[i])));
    }
    if let Some(i) = (0..N_STATE).find(|&i| !(p_clamp[i] > 0.0 && p_clamp[i] <= 4f64.powi(-state_bump[i]))) {
        return Err(bad(&format!("p_clamp[{i}] = {}: must be in (0, 4^-state_bump[{i}]] = (0, {}]", p_clamp[i], 4f64.powi(-state_bump[i]))));
    }
    let max_p_diag: [f64; N_STATE] =
        f.max_p_diag.as_slice().try_into().map_err(|_| bad(&format!("max_p_diag has {} entries, expected {N_STATE}", f.max_p_diag.len())))?;
    let s_diag_max: [f64; N_MEAS] =
        f.s_diag_max.as_slice().try_into().map_err(|_| bad(&format!("s_diag_max has {} entries, expected {N_MEAS}", f.s_diag_max.len())))?;
    let mut max_abs = BTreeMap::new();
    for (name, v) in &f.max_abs {
        let b = Buf::ALL.iter().copied().find(|b| b.name() == name).ok_or_else(|| bad(&format!("max_abs: `{name}` is not a buffer")))?;
        if !v.is_finite() || *v < 0.0 {
            return Err(bad(&format!("max_abs.{name} = {v}: must be finite and non-negative")));
        }
        max_abs.insert(b, *v);
    }
    // Ranges files from before H~'s camera rows had a format of their own: the camera's rows
    // take H's (the one format H~ had).
    if let (None, Some(&h)) = (max_abs.get(&Buf::HCam), max_abs.get(&Buf::H)) {
        max_abs.insert(Buf::HCam, h);
    }
    if let Some(b) = Buf::ALL.iter().find(|b| !max_abs.contains_key(b)) {
        return Err(bad(&format!("max_abs: buffer `{}` is missing", b.name())));
    }
    let gate = f.gate.map(|[gyro, acc, marker]| qekf_core::gate::Thresholds { gyro, acc, marker });
    Ok(Ranges {
        scaling: Scaling { state_exp, meas_exp, whiten: f.whiten, p_clamp, state_bump },
        max_abs,
        source: f.source,
        max_p_diag,
        s_diag_max,
        gate,
    })
}

/// The checked-in ranges (`data/plan/ranges.toml`): the default plan of every engine.
pub fn shipped() -> Result<Ranges> {
    let path = Path::new(SHIPPED_RANGES);
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the shipped ranges {}; regenerate them with `cargo run --release -- envelope`", path.display()))?;
    ranges_from_toml(path, &text)
}

/// How far a sweep row is from the accuracy line: max(mm / 0.1, deg / 0.01), infinite when a
/// word saturated, an update failed, a step left the envelope or the run diverged.
pub fn bump_score(row: &crate::sweep::SweepRow) -> f64 {
    if row.diverged || row.saturations > 0 || row.cholesky_failures > 0 || row.out_of_envelope > 0 || row.errors.non_finite {
        return f64::INFINITY;
    }
    (row.errors.max_pos_mm / crate::sweep::TARGET_MM).max(row.errors.max_att_deg / crate::sweep::TARGET_DEG)
}

/// The smallest relative improvement of [`bump_score`] a step of [`search_bump`] must bring.
pub const BUMP_MIN_GAIN: f64 = 0.01;

/// A greedy search of the plan's extra state exponents on the envelope's own runs (no
/// held-out data): from the envelope's `state_bump`, each round tries one more bit on every
/// state with a covariance (one calibration and fixed-point replays of every run at
/// `word_bits` - 1, `word_bits` and `word_bits` + 1 each) and keeps the best, while it lowers
/// the score by at least [`BUMP_MIN_GAIN`]. The score is the mean of [`bump_score`] over the
/// three word lengths: the largest error of one word length alone is a noisy objective (a
/// change of one buffer's rounding moves it either way), which stops a greedy search early.
/// `report` gets every round's choice. Returns the chosen exponents and their score.
pub fn search_bump(
    setup: &Setup,
    env: &Envelope,
    runs: &[EnvRun],
    whiten: bool,
    word_bits: u32,
    mut report: impl FnMut(&str),
) -> Result<([i32; N_STATE], f64)> {
    use crate::sweep::{self, SetRun, SweepConfig};
    let set: Vec<SetRun> = runs.iter().map(|r| SetRun { label: &r.spec.label, trace: &r.trace, policy: r.spec.policy }).collect();
    let cfg = SweepConfig {
        variant: crate::ekf::Variant::Published,
        policy: LossPolicy::ReuseLast,
        form: Default::default(),
        rounding: qekf_core::qformat::Rounding::Nearest,
        margin_bits: crate::qmodel::plan::DEFAULT_MARGIN_BITS,
    };
    // The f64 references do not depend on the bump: once for the whole search.
    let refs = sweep::set_references(setup, &set, &cfg);
    let score_of = |ranges: &Ranges| -> Result<(f64, crate::sweep::SweepRow)> {
        let (rows, _) = sweep::sweep_set_with(setup, &set, &refs, ranges, word_bits - 1..=word_bits + 1, || {}).map_err(anyhow::Error::msg)?;
        let score = rows.iter().map(bump_score).sum::<f64>() / rows.len() as f64;
        Ok((score, rows[1].clone()))
    };
    let eval =
        |bump: [i32; N_STATE]| -> Result<(f64, crate::sweep::SweepRow)> { score_of(&calibrate_runs_bumped(setup, env, runs, whiten, bump, || {})?) };
    let mut best = env.state_bump;
    let base = calibrate_runs_bumped(setup, env, runs, whiten, best, || {})?;
    let (mut score, row) = score_of(&base)?;
    report(&format!("start {best:?}: score {score:.3} (at W = {word_bits}: {:.4} mm, {:.5} deg)", row.errors.max_pos_mm, row.errors.max_att_deg));
    let states: Vec<usize> = (0..N_STATE).filter(|&i| base.max_p_diag[i] > 0.0).collect();
    loop {
        let mut round: Option<(usize, f64, crate::sweep::SweepRow)> = None;
        for &i in states.iter().filter(|&&i| best[i] < MAX_STATE_BUMP) {
            let mut b = best;
            b[i] += 1;
            let (s, row) = eval(b)?;
            if round.as_ref().map_or(true, |(_, rs, _)| s < *rs) {
                round = Some((i, s, row));
            }
        }
        match round {
            Some((i, s, row)) if s < score * (1.0 - BUMP_MIN_GAIN) => {
                best[i] += 1;
                score = s;
                report(&format!(
                    "state {i} +1 -> {best:?}: score {score:.3} (at W = {word_bits}: {:.4} mm, {:.5} deg)",
                    row.errors.max_pos_mm, row.errors.max_att_deg
                ));
            }
            _ => {
                report("no single bit lowers the score further");
                return Ok((best, score));
            }
        }
    }
}
