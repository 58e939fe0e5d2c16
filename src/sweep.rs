//! Accuracy of the fixed-point model against f64, per word length: the sweep behind
//! `qekf sweep`, its CSV and its plot.

use std::io::Write;
use std::ops::RangeInclusive;
use std::path::Path;

use anyhow::{Context, Result};
use rayon::prelude::*;

use crate::ekf::{self, model::StateMat, F64Published, Filter, LossPolicy, Replay, Variant};
use crate::qmodel::{FixedEngine, FixedStats, Ranges, ScalingPlan, UpdateForm};
use crate::setup::Setup;
use crate::trace::Trace;
use qekf_core::qformat::Rounding;

/// Errors of one run against another, over every step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseErrors {
    pub max_pos_mm: f64,
    pub rms_pos_mm: f64,
    pub max_att_deg: f64,
    pub rms_att_deg: f64,
    /// Some state is not finite.
    pub non_finite: bool,
}

/// Position (mm) and attitude (deg) errors of `ours` against `reference`, row by row.
pub fn pose_errors(ours: &Replay, reference: &Replay) -> PoseErrors {
    let n = ours.rows.len().min(reference.rows.len()).max(1) as f64;
    let mut e = PoseErrors::default();
    let (mut sp, mut sa) = (0.0, 0.0);
    for (a, b) in ours.rows.iter().zip(&reference.rows) {
        if !a.x.iter().all(|v| v.is_finite()) {
            e.non_finite = true;
            continue;
        }
        let (dp, da) = ekf::filter::pose_deviation(&a.x, &b.x);
        e.max_pos_mm = e.max_pos_mm.max(dp);
        e.max_att_deg = e.max_att_deg.max(da);
        sp += dp * dp;
        sa += da * da;
    }
    e.rms_pos_mm = (sp / n).sqrt();
    e.rms_att_deg = (sa / n).sqrt();
    e
}

/// A fixed-point replay is called diverged when a state is not finite, the pose is further
/// than this from f64 at some step, or more than half of its updates failed (it no longer
/// tracks: it only predicts).
pub const DIVERGED_MM: f64 = 100.0;
pub const DIVERGED_DEG: f64 = 10.0;

/// The accuracy target of the sweep's closing line.
pub const TARGET_MM: f64 = 0.1;
pub const TARGET_DEG: f64 = 0.01;

/// One row of the sweep CSV.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepRow {
    pub word_bits: u32,
    pub errors: PoseErrors,
    pub saturations: u64,
    pub cholesky_failures: usize,
    pub diverged: bool,
    /// Measurement groups the innovation gate rejected (fixed point).
    pub gate_rejections: u64,
    /// Steps that left the plan's envelope.
    pub out_of_envelope: usize,
    /// Runs behind the row (1 on a single trace).
    pub runs: usize,
}

impl SweepRow {
    pub fn within(&self, mm: f64, deg: f64) -> bool {
        !self.diverged && self.saturations == 0 && self.cholesky_failures == 0 && self.errors.max_pos_mm <= mm && self.errors.max_att_deg <= deg
    }
}

/// The CSV header of the sweep.
pub const SWEEP_HEADER: &str = "word_bits,max_pos_err_mm,rms_pos_err_mm,max_att_err_deg,rms_att_err_deg,saturations,cholesky_failures,diverged,gate_rejections,out_of_envelope,runs";

/// What every run of a sweep shares.
#[derive(Debug, Clone)]
pub struct SweepConfig {
    pub variant: Variant,
    pub policy: LossPolicy,
    pub form: UpdateForm,
    pub rounding: Rounding,
    pub margin_bits: i32,
}

/// The f64 run the fixed-point runs are measured against.
pub fn f64_replay(setup: &Setup, trace: &Trace, cfg: &SweepConfig) -> Replay {
    let mut f = Filter::new(setup.clone(), cfg.variant, cfg.policy, F64Published::new(&StateMat::zeros()));
    ekf::replay(&mut f, trace, |_| {})
}

/// One fixed-point replay with a plan.
pub fn fixed_replay(setup: &Setup, trace: &Trace, plan: &ScalingPlan, cfg: &SweepConfig) -> (Replay, FixedStats) {
    let mut f = Filter::new(setup.clone(), cfg.variant, cfg.policy, FixedEngine::fixed(plan, cfg.form));
    let r = ekf::replay(&mut f, trace, |_| {});
    (r, f.engine.arith.stats.clone())
}

/// Evaluates one word length.
pub fn sweep_point(setup: &Setup, trace: &Trace, ranges: &Ranges, reference: &Replay, word_bits: u32, cfg: &SweepConfig) -> Result<SweepRow, String> {
    let plan = ranges.plan(word_bits, cfg.rounding, cfg.margin_bits)?;
    Ok(plan_row(setup, trace, &plan, reference, cfg))
}

/// One fixed-point replay with `plan` against `reference`, as a sweep row.
fn plan_row(setup: &Setup, trace: &Trace, plan: &ScalingPlan, reference: &Replay, cfg: &SweepConfig) -> SweepRow {
    let (r, stats) = fixed_replay(setup, trace, plan, cfg);
    let errors = pose_errors(&r, reference);
    let diverged = errors.non_finite || errors.max_pos_mm > DIVERGED_MM || errors.max_att_deg > DIVERGED_DEG || 2 * r.stats.failures > r.stats.steps;
    SweepRow {
        word_bits: plan.word_bits,
        errors,
        saturations: stats.total_saturations(),
        cholesky_failures: r.stats.failures,
        diverged,
        gate_rejections: r.stats.gate.total() as u64,
        out_of_envelope: r.stats.out_of_envelope,
        runs: 1,
    }
}

/// The f64 reference of every run of a set, each with its run's config (its loss policy):
/// what [`sweep_set_with`] compares with (it depends on the runs and `cfg` only, not on the
/// plan, so a search over plans computes it once).
pub fn set_references(setup: &Setup, runs: &[SetRun], cfg: &SweepConfig) -> Vec<(Replay, SweepConfig)> {
    runs.par_iter()
        .map(|r| {
            let c = SweepConfig { policy: r.policy, ..cfg.clone() };
            (f64_replay(setup, r.trace, &c), c)
        })
        .collect()
}

/// One run of a set: a trace under its loss policy.
#[derive(Debug, Clone)]
pub struct SetRun<'a> {
    pub label: &'a str,
    pub trace: &'a Trace,
    pub policy: LossPolicy,
}

/// The rows of several runs combined: the largest errors (max and rms), the sums of the
/// counters; diverged if any run diverged.
pub fn combine(word_bits: u32, rows: &[SweepRow]) -> SweepRow {
    let mut out = SweepRow {
        word_bits,
        errors: PoseErrors::default(),
        saturations: 0,
        cholesky_failures: 0,
        diverged: false,
        gate_rejections: 0,
        out_of_envelope: 0,
        runs: 0,
    };
    for r in rows {
        let (e, o) = (&r.errors, &mut out.errors);
        o.max_pos_mm = o.max_pos_mm.max(e.max_pos_mm);
        o.rms_pos_mm = o.rms_pos_mm.max(e.rms_pos_mm);
        o.max_att_deg = o.max_att_deg.max(e.max_att_deg);
        o.rms_att_deg = o.rms_att_deg.max(e.rms_att_deg);
        o.non_finite |= e.non_finite;
        out.saturations += r.saturations;
        out.cholesky_failures += r.cholesky_failures;
        out.diverged |= r.diverged;
        out.gate_rejections += r.gate_rejections;
        out.out_of_envelope += r.out_of_envelope;
        out.runs += r.runs;
    }
    out
}

/// [`sweep`] over a set of runs (each under its own loss policy; `cfg.policy` is ignored): per
/// word length, the runs [`combine`]d. Also returns the f64 reference's gate rejections.
pub fn sweep_set(
    setup: &Setup,
    runs: &[SetRun],
    ranges: &Ranges,
    words: RangeInclusive<u32>,
    cfg: &SweepConfig,
    progress: impl Fn() + Sync,
) -> Result<(Vec<SweepRow>, u64), String> {
    let refs = set_references(setup, runs, cfg);
    sweep_set_with(setup, runs, &refs, ranges, words, progress)
}

/// [`sweep_set`] against references already computed ([`set_references`] of the same runs).
pub fn sweep_set_with(
    setup: &Setup,
    runs: &[SetRun],
    refs: &[(Replay, SweepConfig)],
    ranges: &Ranges,
    words: RangeInclusive<u32>,
    progress: impl Fn() + Sync,
) -> Result<(Vec<SweepRow>, u64), String> {
    if refs.len() != runs.len() {
        return Err(format!("{} references for {} runs", refs.len(), runs.len()));
    }
    let f64_gate: u64 = refs.iter().map(|(r, _)| r.stats.gate.total() as u64).sum();
    let words: Vec<u32> = words.collect();
    let mut rows = words
        .par_iter()
        .map(|&w| {
            let per_run = runs
                .iter()
                .zip(refs)
                .map(|(r, (reference, c))| sweep_point(setup, r.trace, ranges, reference, w, c))
                .collect::<Result<Vec<_>, _>>()?;
            progress();
            Ok(combine(w, &per_run))
        })
        .collect::<Result<Vec<_>, String>>()?;
    rows.sort_by_key(|r| r.word_bits);
    Ok((rows, f64_gate))
}

/// Extra bits [`attribute`] gives the buffers it does not examine.
pub const ATTRIBUTE_EXTRA_BITS: u32 = 12;

/// What each buffer's format costs at one word length, on a set of runs: per buffer, the
/// combined errors against f64 with that buffer at the plan's format and every other buffer
/// [`ATTRIBUTE_EXTRA_BITS`] wider (more fraction bits, the same integer bits). The first row
/// (`None`) has every buffer wider: the floor. A buffer whose row is near the plan's own error
/// is the one that costs the bits (`qekf sweep --attribute W`). Mixed word lengths exist only in
/// the model (the hardware has one W); this is a measurement, not a build.
pub fn attribute(
    setup: &Setup,
    runs: &[SetRun],
    ranges: &Ranges,
    word_bits: u32,
    cfg: &SweepConfig,
    progress: impl Fn() + Sync,
) -> Result<Vec<(Option<crate::qmodel::Buf>, SweepRow)>, String> {
    use crate::qmodel::Buf;
    use qekf_core::qformat::QFormat;
    let plan = ranges.plan(word_bits, cfg.rounding, cfg.margin_bits)?;
    let widen = |p: &mut ScalingPlan, b: Buf| -> Result<(), String> {
        let q = p.formats[b as usize];
        p.formats[b as usize] = QFormat::new(q.word_bits + ATTRIBUTE_EXTRA_BITS, q.frac_bits + ATTRIBUTE_EXTRA_BITS as i32)
            .map_err(|e| format!("buffer {}: {e}", b.name()))?;
        Ok(())
    };
    let mut wide = plan.clone();
    for b in Buf::ALL {
        widen(&mut wide, b)?;
    }
    let mut variants: Vec<(Option<Buf>, ScalingPlan)> = vec![(None, wide.clone())];
    for b in Buf::ALL {
        let mut p = wide.clone();
        p.formats[b as usize] = plan.formats[b as usize];
        variants.push((Some(b), p));
    }
    let refs = set_references(setup, runs, cfg);
    Ok(variants
        .par_iter()
        .map(|(b, p)| {
            let per_run: Vec<SweepRow> = runs.iter().zip(&refs).map(|(r, (reference, c))| plan_row(setup, r.trace, p, reference, c)).collect();
            progress();
            (*b, combine(word_bits, &per_run))
        })
        .collect())
}

/// Runs every word length in parallel; `progress` is called once per finished word length.
pub fn sweep(
    setup: &Setup,
    trace: &Trace,
    ranges: &Ranges,
    words: RangeInclusive<u32>,
    cfg: &SweepConfig,
    progress: impl Fn() + Sync,
) -> Result<Vec<SweepRow>, String> {
    let reference = f64_replay(setup, trace, cfg);
    let words: Vec<u32> = words.collect();
    let mut rows = words
        .par_iter()
        .map(|&w| {
            let r = sweep_point(setup, trace, ranges, &reference, w, cfg);
            progress();
            r
        })
        .collect::<Result<Vec<_>, _>>()?;
    rows.sort_by_key(|r| r.word_bits);
    Ok(rows)
}

/// The smallest word length from which on every longer one stays within the target too.
pub fn smallest_sufficient(rows: &[SweepRow], mm: f64, deg: f64) -> Option<u32> {
    let mut best = None;
    for r in rows.iter().rev() {
        if r.within(mm, deg) {
            best = Some(r.word_bits);
        } else {
            break;
        }
    }
    best
}

pub fn write_csv(mut w: impl Write, rows: &[SweepRow]) -> std::io::Result<()> {
    writeln!(w, "{SWEEP_HEADER}")?;
    for r in rows {
        let e = &r.errors;
        writeln!(
            w,
            "{},{:?},{:?},{:?},{:?},{},{},{},{},{},{}",
            r.word_bits,
            e.max_pos_mm,
            e.rms_pos_mm,
            e.max_att_deg,
            e.rms_att_deg,
            r.saturations,
            r.cholesky_failures,
            r.diverged,
            r.gate_rejections,
            r.out_of_envelope,
            r.runs
        )?;
    }
    Ok(())
}

/// Error vs word length, log scale, with the targets drawn in.
pub fn plot_svg(path: &Path, rows: &[SweepRow], title: &str) -> Result<()> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).context("plot")?;
    let (lo, hi) = (rows.first().map_or(8, |r| r.word_bits), rows.last().map_or(64, |r| r.word_bits));
    let floor = 1e-10;
    let ceil = 1e4;
    let clamp = |v: f64| v.clamp(floor, ceil);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(lo as f64..hi as f64, (floor..ceil).log_scale())
        .context("plot")?;
    chart
        .configure_mesh()
        .x_desc("word length W (bits)")
        .y_desc("max error vs f64 (mm, deg)")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .draw()
        .context("plot")?;
    let series: [(&str, RGBColor, fn(&SweepRow) -> f64); 4] = [
        ("max position error (mm)", BLUE, |r| r.errors.max_pos_mm),
        ("rms position error (mm)", CYAN, |r| r.errors.rms_pos_mm),
        ("max attitude error (deg)", RED, |r| r.errors.max_att_deg),
        ("rms attitude error (deg)", MAGENTA, |r| r.errors.rms_att_deg),
    ];
    for (name, color, f) in series {
        let pts: Vec<(f64, f64)> = rows.iter().filter(|r| !r.diverged).map(|r| (r.word_bits as f64, clamp(f(r)))).collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))
            .context("plot")?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 3, color.filled()))).context("plot")?;
    }
    for (v, name, color) in [(TARGET_MM, "target 0.1 mm", BLUE), (TARGET_DEG, "target 0.01 deg", RED)] {
        chart
            .draw_series(LineSeries::new(vec![(lo as f64, v), (hi as f64, v)], color.mix(0.5).stroke_width(1)))
            .context("plot")?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.mix(0.5)));
    }
    let div: Vec<(f64, f64)> = rows.iter().filter(|r| r.diverged || r.cholesky_failures > 0).map(|r| (r.word_bits as f64, ceil / 2.0)).collect();
    chart
        .draw_series(div.iter().map(|&p| Cross::new(p, 5, BLACK.stroke_width(2))))
        .context("plot")?
        .label("diverged / Cholesky failed")
        .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(2)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .context("plot")?;
    root.present().context("plot")?;
    Ok(())
}
