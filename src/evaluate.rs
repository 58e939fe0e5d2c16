//! Accuracy against a truth trajectory, as Table 7 of the paper reports it: per axis (x, y, z in
//! mm; roll, pitch, yaw in deg) the mean, standard deviation and largest absolute value of the
//! error `estimate - truth`, skipping the first 30 samples (the start-up calibration the paper
//! excludes, the gray band of Figs. 8 and 9); and, for every stretch of lost input, how many
//! samples the filter needs once the data is back to return within 2x its steady-state error
//! (Fig. 11). Plots (SVG): truth vs estimate and the error over time per axis, the calibration
//! and the loss windows shaded as in Figs. 8, 9 and 11.
//!
//! Definitions.
//! - Errors per sample: position `1000 (p_est - p_true)` mm per axis; Euler angles in degrees,
//!   `rpy_est - rpy_true` wrapped to (-180, 180]. mean and the sample standard deviation (n - 1)
//!   over the samples with index >= skip; max is the largest |error|.
//! - Steady-state error: the rms of the position error norm (mm) and of the attitude error (the
//!   rotation angle between estimated and true attitude, deg) over the samples with index >=
//!   skip that are neither inside a loss window nor within [`SETTLE_SAMPLES`] after one.
//! - Recovery of a window `start..end` (the data is back at `end`): the number of filter steps
//!   with data back, counting the step at `end` as 1, until both errors are within
//!   `factor` x steady state; `None` if that does not happen before the next window or the end.
//!
//! Loss windows are read off the trace itself: maximal runs of samples with the markers
//! incomplete (IMU present), the IMU lost (markers complete) or both lost.

use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::Context;
use nalgebra::Vector4;
use plotters::prelude::*;

use crate::ekf::model::{idx, StateVec};
use crate::ekf::{self, CovarianceEngine, Filter, LossPolicy, RunStats, Variant};
use crate::platform::quat_from_rpy;
use crate::simulate::{LossKind, LossWindow, Truth};
use crate::trace::Trace;

/// Samples skipped at the start (the paper's calibration, n = 0..30).
pub const CALIBRATION_SAMPLES: usize = 30;
/// "Recovered" means back within this factor of the steady-state error.
pub const RECOVERY_FACTOR: f64 = 2.0;
/// Samples after a loss window left out of the steady-state error.
pub const SETTLE_SAMPLES: usize = 10;
/// Names of the six error axes.
pub const AXES: [&str; 6] = ["x (mm)", "y (mm)", "z (mm)", "roll (deg)", "pitch (deg)", "yaw (deg)"];

/// Options of an evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    pub skip: usize,
    pub factor: f64,
    pub settle: usize,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions { skip: CALIBRATION_SAMPLES, factor: RECOVERY_FACTOR, settle: SETTLE_SAMPLES }
    }
}

/// mean, standard deviation (n - 1) and max |e| of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisStats {
    pub mean: f64,
    pub std: f64,
    pub max_abs: f64,
}

impl AxisStats {
    fn of(values: impl Iterator<Item = f64> + Clone) -> AxisStats {
        let n = values.clone().count();
        if n == 0 {
            return AxisStats { mean: f64::NAN, std: f64::NAN, max_abs: f64::NAN };
        }
        let mean = values.clone().sum::<f64>() / n as f64;
        let var = if n > 1 { values.clone().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64 } else { 0.0 };
        let max_abs = values.fold(0.0f64, |m, v| m.max(v.abs()));
        AxisStats { mean, std: var.sqrt(), max_abs }
    }
}

/// One evaluated sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalRow {
    pub k: i64,
    /// Truth: x, y, z (mm), roll, pitch, yaw (deg).
    pub truth: [f64; 6],
    /// Estimate, same units.
    pub estimate: [f64; 6],
    /// estimate - truth (angles wrapped).
    pub error: [f64; 6],
    /// |p_est - p_true| (mm).
    pub position_error: f64,
    /// Rotation angle between estimated and true attitude (deg).
    pub attitude_error: f64,
}

/// How the filter came back after one loss window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recovery {
    pub window: LossWindow,
    /// Largest errors from the start of the window to the sample the data is back.
    pub peak_position_mm: f64,
    pub peak_attitude_deg: f64,
    /// Steps with data back until within factor x steady state (1 = the first one).
    pub samples: Option<usize>,
}

/// A Table-7-style report.
#[derive(Debug, Clone)]
pub struct Report {
    pub engine: String,
    pub variant: Variant,
    pub policy: LossPolicy,
    pub trace: PathBuf,
    pub truth: PathBuf,
    pub options: EvalOptions,
    /// Samples in the statistics.
    pub used: usize,
    /// x, y, z (mm), roll, pitch, yaw (deg).
    pub axes: [AxisStats; 6],
    pub steady_position_mm: f64,
    pub steady_attitude_deg: f64,
    pub windows: Vec<LossWindow>,
    pub recoveries: Vec<Recovery>,
    pub rows: Vec<EvalRow>,
    pub stats: RunStats,
}

impl Report {
    /// Largest |position error| over the three axes (mm).
    pub fn max_position_mm(&self) -> f64 {
        self.axes[..3].iter().map(|a| a.max_abs).fold(0.0, f64::max)
    }
    /// Largest |Euler angle error| over the three axes (deg).
    pub fn max_attitude_deg(&self) -> f64 {
        self.axes[3..].iter().map(|a| a.max_abs).fold(0.0, f64::max)
    }
    /// The slowest recovery (`None` inside if some window never recovered).
    pub fn worst_recovery(&self) -> Option<Option<usize>> {
        self.recoveries.iter().map(|r| r.samples).reduce(|a, b| match (a, b) {
            (Some(a), Some(b)) => Some(a.max(b)),
            _ => None,
        })
    }
}

fn kind_name(k: LossKind) -> &'static str {
    match k {
        LossKind::Markers => "markers lost",
        LossKind::Imu => "IMU lost",
        LossKind::All => "all data lost",
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "engine {}, variant {:?}, loss policy {:?}", self.engine, self.variant, self.policy)?;
        writeln!(f, "trace {}, truth {}", self.trace.display(), self.truth.display())?;
        writeln!(f, "error = estimate - truth over {} samples (the first {} skipped as calibration)", self.used, self.options.skip)?;
        write!(f, "{:<8}", "")?;
        for a in AXES {
            write!(f, " {a:>11}")?;
        }
        writeln!(f)?;
        for (name, get) in
            [("mean", (|a: &AxisStats| a.mean) as fn(&AxisStats) -> f64), ("std", |a: &AxisStats| a.std), ("max |e|", |a: &AxisStats| a.max_abs)]
        {
            write!(f, "{name:<8}")?;
            for a in &self.axes {
                write!(f, " {:>11.4}", get(a))?;
            }
            writeln!(f)?;
        }
        writeln!(f, "worst case: {:.3} mm, {:.4} deg", self.max_position_mm(), self.max_attitude_deg())?;
        writeln!(f, "steady-state error (rms outside loss windows): {:.3} mm, {:.4} deg", self.steady_position_mm, self.steady_attitude_deg)?;
        for r in &self.recoveries {
            let back = match r.samples {
                Some(n) => format!("back within {}x steady state after {n} sample(s)", self.options.factor),
                None => format!("NOT back within {}x steady state before the next loss or the end", self.options.factor),
            };
            writeln!(
                f,
                "n = {}..{} ({}): peak {:.3} mm, {:.4} deg; {back}",
                r.window.start,
                r.window.end,
                kind_name(r.window.kind),
                r.peak_position_mm,
                r.peak_attitude_deg
            )?;
        }
        let st = &self.stats;
        write!(
            f,
            "input: imu reused {}, markers reused {}, camera rows dropped {}; failed updates {}",
            st.imu_reused, st.camera_reused, st.camera_absent, st.failures
        )
    }
}

/// Errors of an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("the truth {truth} has no sample k = {k}, which the trace has")]
    TruthMissing { k: i64, truth: PathBuf },
    #[error("the trace has {len} samples; more than the {skip} skipped calibration samples are needed")]
    TooShort { len: usize, skip: usize },
}

/// The loss windows of a trace (maximal runs of samples of one [`LossKind`]).
pub fn loss_windows(trace: &Trace) -> Vec<LossWindow> {
    let mut out: Vec<LossWindow> = Vec::new();
    for s in &trace.samples {
        let kind = match (s.imu.is_some(), s.markers_complete().is_some()) {
            (true, true) => None,
            (true, false) => Some(LossKind::Markers),
            (false, true) => Some(LossKind::Imu),
            (false, false) => Some(LossKind::All),
        };
        let Some(kind) = kind else { continue };
        match out.last_mut() {
            Some(w) if w.end == s.k && w.kind == kind => w.end = s.k + 1,
            _ => out.push(LossWindow { start: s.k, end: s.k + 1, kind }),
        }
    }
    out
}

fn wrap_deg(d: f64) -> f64 {
    let w = (d + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 {
        180.0
    } else {
        w
    }
}

fn rotation_angle_deg(a: &Vector4<f64>, b: &Vector4<f64>) -> f64 {
    let (a, b) = (a.normalize(), b.normalize());
    let (va, vb) = (a.fixed_rows::<3>(1), b.fixed_rows::<3>(1));
    let vec = vb * a[0] - va * b[0] - va.cross(&vb);
    (2.0 * vec.norm().atan2(a.dot(&b).abs())).to_degrees()
}

fn eval_row(k: i64, x: &StateVec, truth: &crate::simulate::TruthSample) -> EvalRow {
    let (p, rpy) = ekf::filter::pose_mm_deg(x);
    let estimate = [p[0], p[1], p[2], rpy[0], rpy[1], rpy[2]];
    let tp = truth.p * 1000.0;
    let tr = truth.rpy.map(f64::to_degrees);
    let t = [tp.x, tp.y, tp.z, tr.x, tr.y, tr.z];
    let error: [f64; 6] = std::array::from_fn(|i| if i < 3 { estimate[i] - t[i] } else { wrap_deg(estimate[i] - t[i]) });
    let q = x.fixed_rows::<4>(idx::Q).into_owned();
    EvalRow {
        k,
        truth: t,
        estimate,
        error,
        position_error: (error[0].powi(2) + error[1].powi(2) + error[2].powi(2)).sqrt(),
        attitude_error: rotation_angle_deg(&q, &quat_from_rpy(&truth.rpy)),
    }
}

/// Runs the filter over the trace and compares it with the truth (default options).
pub fn evaluate<E: CovarianceEngine>(filter: Filter<E>, trace: &Trace, truth: &Truth) -> Result<Report, EvalError> {
    evaluate_with(filter, trace, truth, &EvalOptions::default(), |_| {})
}

/// [`evaluate`] with options and a progress callback (called with each sample index).
pub fn evaluate_with<E: CovarianceEngine>(
    mut filter: Filter<E>,
    trace: &Trace,
    truth: &Truth,
    opts: &EvalOptions,
    progress: impl FnMut(usize),
) -> Result<Report, EvalError> {
    if trace.len() <= opts.skip {
        return Err(EvalError::TooShort { len: trace.len(), skip: opts.skip });
    }
    // Check the alignment before spending time on the replay.
    for s in &trace.samples {
        if truth.get(s.k).is_none() {
            return Err(EvalError::TruthMissing { k: s.k, truth: truth.source.clone() });
        }
    }
    let replay = ekf::replay(&mut filter, trace, progress);
    let rows: Vec<EvalRow> = replay.rows.iter().map(|r| eval_row(r.k, &r.x, truth.get(r.k).expect("checked above"))).collect();
    let used_rows = &rows[opts.skip..];
    let axes: [AxisStats; 6] = std::array::from_fn(|a| AxisStats::of(used_rows.iter().map(move |r| r.error[a])));
    let windows = loss_windows(trace);

    let k0 = rows[0].k;
    let clean = |r: &EvalRow| r.k - k0 >= opts.skip as i64 && !windows.iter().any(|w| r.k >= w.start && r.k < w.end + opts.settle as i64);
    let rms = |f: fn(&EvalRow) -> f64| {
        let (n, s) = rows.iter().filter(|r| clean(r)).fold((0usize, 0.0), |(n, s), r| (n + 1, s + f(r).powi(2)));
        if n == 0 {
            f64::NAN
        } else {
            (s / n as f64).sqrt()
        }
    };
    let steady_position_mm = rms(|r| r.position_error);
    let steady_attitude_deg = rms(|r| r.attitude_error);
    let (tp, ta) = (opts.factor * steady_position_mm, opts.factor * steady_attitude_deg);

    let mut recoveries = Vec::new();
    for (i, w) in windows.iter().enumerate() {
        let limit = windows.get(i + 1).map_or(i64::MAX, |n| n.start);
        let (mut pp, mut pa) = (0.0f64, 0.0f64);
        for r in rows.iter().filter(|r| r.k >= w.start && r.k <= w.end) {
            pp = pp.max(r.position_error);
            pa = pa.max(r.attitude_error);
        }
        let samples = rows
            .iter()
            .filter(|r| r.k >= w.end && r.k < limit)
            .find(|r| r.position_error <= tp && r.attitude_error <= ta)
            .map(|r| (r.k - w.end + 1) as usize);
        recoveries.push(Recovery { window: *w, peak_position_mm: pp, peak_attitude_deg: pa, samples });
    }

    Ok(Report {
        engine: filter.engine.name(),
        variant: filter.variant,
        policy: filter.policy,
        trace: trace.source.clone(),
        truth: truth.source.clone(),
        options: *opts,
        used: used_rows.len(),
        axes,
        steady_position_mm,
        steady_attitude_deg,
        windows,
        recoveries,
        rows,
        stats: replay.stats,
    })
}

/// Writes the per-sample errors as CSV (`k`, truth, estimate and error per axis, the two norms).
pub fn write_errors(report: &Report, mut w: impl std::io::Write) -> std::io::Result<()> {
    let names = ["x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg"];
    let mut header = vec!["k".to_string()];
    for pre in ["truth", "est", "err"] {
        header.extend(names.iter().map(|n| format!("{pre}_{n}")));
    }
    header.push("pos_err_mm".into());
    header.push("att_err_deg".into());
    writeln!(w, "{}", header.join(","))?;
    for r in &report.rows {
        write!(w, "{}", r.k)?;
        for v in r.truth.iter().chain(&r.estimate).chain(&r.error) {
            write!(w, ",{v}")?;
        }
        writeln!(w, ",{},{}", r.position_error, r.attitude_error)?;
    }
    Ok(())
}

const GRAY: RGBColor = RGBColor(150, 150, 150);
const ORANGE: RGBColor = RGBColor(255, 165, 0);
const PURPLE: RGBColor = RGBColor(160, 90, 200);

fn shade(kind: LossKind) -> RGBColor {
    match kind {
        LossKind::Markers => ORANGE,
        LossKind::All => RED,
        LossKind::Imu => PURPLE,
    }
}

fn range_of(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-6);
    (lo - pad, hi + pad)
}

fn plot_panels(report: &Report, path: &Path, title: &str, errors: bool) -> anyhow::Result<()> {
    let err = |e: &dyn fmt::Display| anyhow::anyhow!("cannot draw {}: {e}", path.display());
    let root = SVGBackend::new(path, (1100, 1500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(|e| err(&e))?;
    let rows = &report.rows;
    let (k0, k1) = (rows[0].k as f64, rows[rows.len() - 1].k as f64);
    for (a, area) in root.split_evenly((6, 1)).iter().enumerate() {
        let (ylo, yhi) = if errors {
            range_of(rows[report.options.skip.min(rows.len() - 1)..].iter().map(|r| r.error[a]).chain([0.0]))
        } else {
            range_of(rows.iter().flat_map(|r| [r.truth[a], r.estimate[a]]))
        };
        let mut chart = ChartBuilder::on(area)
            .caption(if errors { format!("error {}", AXES[a]) } else { AXES[a].to_string() }, ("sans-serif", 16))
            .margin(6)
            .x_label_area_size(22)
            .y_label_area_size(70)
            .build_cartesian_2d(k0..k1.max(k0 + 1.0), ylo..yhi)
            .map_err(|e| err(&e))?;
        chart.configure_mesh().x_desc("n").light_line_style(WHITE.mix(0.0)).draw().map_err(|e| err(&e))?;
        let calib = (k0, k0 + report.options.skip as f64);
        let bands = std::iter::once((calib.0, calib.1, GRAY)).chain(report.windows.iter().map(|w| (w.start as f64, w.end as f64, shade(w.kind))));
        chart.draw_series(bands.map(|(x0, x1, c)| Rectangle::new([(x0, ylo), (x1, yhi)], c.mix(0.25).filled()))).map_err(|e| err(&e))?;
        if errors {
            chart.draw_series(LineSeries::new([(k0, 0.0), (k1, 0.0)], BLACK.mix(0.5))).map_err(|e| err(&e))?;
            chart
                .draw_series(LineSeries::new(rows.iter().map(|r| (r.k as f64, r.error[a])), &BLUE))
                .map_err(|e| err(&e))?
                .label("estimate - truth")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
        } else {
            chart
                .draw_series(LineSeries::new(rows.iter().map(|r| (r.k as f64, r.truth[a])), &BLACK))
                .map_err(|e| err(&e))?
                .label("truth")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
            chart
                .draw_series(LineSeries::new(rows.iter().map(|r| (r.k as f64, r.estimate[a])), &RED))
                .map_err(|e| err(&e))?
                .label("estimate")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// The files [`plot`] writes into its directory.
pub const PLOT_FILES: [&str; 2] = ["pose.svg", "error.svg"];

/// Writes `pose.svg` (truth vs estimate per axis, Figs. 8-9 top) and `error.svg` (error over
/// time, Figs. 8-9 bottom) into `dir`; gray: calibration, orange: markers lost, red: all data
/// lost, purple: IMU lost. Returns the files written.
pub fn plot(report: &Report, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let what = format!("{} / {:?} / {:?}", report.engine, report.variant, report.policy);
    let pose = dir.join(PLOT_FILES[0]);
    crate::output::write_via_temp(&pose, |tmp| plot_panels(report, tmp, &format!("truth (black) vs estimate (red): {what}"), false))?;
    let error = dir.join(PLOT_FILES[1]);
    crate::output::write_via_temp(&error, |tmp| plot_panels(report, tmp, &format!("estimation error: {what}"), true))?;
    Ok(vec![pose, error])
}
