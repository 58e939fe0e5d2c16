//! The deployed system's filter, run on the host: `qekf_core::filter` (the M3's integer host
//! share, the hot spots on the bit-exact datapath or on a coprocessor) fed exactly as the
//! firmware feeds it: each sample quantised to the sensor packets' counts and pixels (what
//! `firmware/build.rs` encodes), decoded to words by `InputScale`. `qekf replay --host m3`
//! and `qekf cosim` (which reads the firmware's `state,` lines back with
//! [`parse_state_line`]) write their states CSV from here, so the two are byte-identical when
//! the words are.

use anyhow::{bail, Context, Result};
use qekf_core::filter::{self, Filter, FilterConfig, HotSpots, InputScale, LossPolicy as CoreLoss, RunStats, Sample, StepReport};
use qekf_core::gate::Thresholds;
use qekf_core::host::{self, HostConfig, SetupF64, State};
use qekf_core::plan::PlanWords;
use qekf_core::program::UpdateForm;
use qekf_core::protocol::{ImuSample, ImuScale, MarkerSet};
use qekf_core::qformat::QFormat;

use crate::ekf::model::StateVec;
use crate::ekf::{LossPolicy, StateRow, Variant};
use crate::setup::Setup;
use crate::trace::Trace;
use crate::N_STATE;

fn arr3(m: &nalgebra::Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)]))
}

/// The setup's constants as the no_std host share takes them (the firmware's `build.rs`
/// parses the same values from setup.toml).
pub fn setup_f64(s: &Setup) -> SetupF64 {
    SetupF64 {
        ts: s.filter.ts,
        gravity: s.filter.gravity.into(),
        r_imu: arr3(&s.imu.r_imu),
        o_imu: s.imu.o_imu.into(),
        k_int: arr3(&s.camera.k_int),
        r_cam: arr3(&s.camera.r_cam),
        markers: s.markers.map(Into::into),
        qx_diag: s.filter.qx_diag.into(),
        qz_diag: s.filter.qz_diag.into(),
    }
}

/// `trace` as the sensor packets carry it, back in physical units: the IMU in the sensor's
/// counts, the markers rounded to whole pixels. The f64 engines on this trace see the inputs
/// the M3 sees, so a comparison with the M3 measures its arithmetic, not the packets'
/// quantisation (which, on a simulated trace with sub-pixel markers, is ~1-3 mm).
pub fn as_packets(trace: &Trace) -> Result<Trace> {
    let scale = ImuScale::LSM6DS3H;
    let mut out = trace.clone();
    for s in &mut out.samples {
        if let Some(i) = &mut s.imu {
            let q = ImuSample::from_physical(i.gyro.into(), i.acc.into(), &scale)
                .map_err(|e| anyhow::anyhow!("{}: k = {}: IMU sample does not fit the sensor's counts: {e}", trace.source.display(), s.k))?;
            i.gyro = q.gyro_rad_s(&scale).into();
            i.acc = q.acc_m_s2(&scale).into();
        }
        let px = s.markers.map(|m| m.map_or([-1.0, -1.0], |p| [p.x, p.y]));
        let m =
            MarkerSet::from_pixels(px).map_err(|e| anyhow::anyhow!("{}: k = {}: markers do not fit the packet: {e}", trace.source.display(), s.k))?;
        for (i, (dst, p)) in s.markers.iter_mut().zip(m.to_pixels()).enumerate() {
            *dst = m.seen(i).then(|| nalgebra::Vector2::new(p[0], p[1]));
        }
    }
    Ok(out)
}

/// The firmware's inputs: each sample as the sensor packets carry it, decoded to words.
pub fn samples(trace: &Trace) -> Result<Vec<(i64, Sample)>> {
    let scale = ImuScale::LSM6DS3H;
    let conv = InputScale::new(&scale).map_err(|e| anyhow::anyhow!("IMU scale: {e}"))?;
    trace
        .samples
        .iter()
        .map(|s| {
            let imu = match s.imu {
                Some(i) => Some(
                    ImuSample::from_physical(i.gyro.into(), i.acc.into(), &scale)
                        .map_err(|e| anyhow::anyhow!("{}: k = {}: IMU sample does not fit the sensor's counts: {e}", trace.source.display(), s.k))?,
                ),
                None => None,
            };
            let px = s.markers.map(|m| m.map_or([-1.0, -1.0], |p| [p.x, p.y]));
            let markers = MarkerSet::from_pixels(px)
                .map_err(|e| anyhow::anyhow!("{}: k = {}: markers do not fit the packet: {e}", trace.source.display(), s.k))?;
            Ok((s.k, conv.sample(imu.as_ref(), &markers)))
        })
        .collect()
}

/// How the deployed filter is configured (the firmware's: published gyro rows, symmetric
/// update, the paper's loss policy, the setup's gate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct M3Options {
    pub variant: Variant,
    pub form: UpdateForm,
    pub policy: LossPolicy,
    pub gate: Option<Thresholds>,
}

impl M3Options {
    /// What the firmware runs with `setup`.
    pub fn firmware(setup: &Setup) -> M3Options {
        M3Options { variant: Variant::Published, form: UpdateForm::Symmetric, policy: LossPolicy::ReuseLast, gate: Some(setup.gate) }
    }
}

/// The filter's configuration for a plan.
pub fn filter_config(setup: &Setup, plan: PlanWords, o: &M3Options) -> Result<FilterConfig> {
    let host = HostConfig::from_f64(&setup_f64(setup))
        .map_err(|e| anyhow::anyhow!("{}: a constant does not fit the M3's formats: {e}", setup.source.display()))?;
    let variant = match o.variant {
        Variant::Published => host::Variant::Published,
        Variant::Corrected => host::Variant::Corrected,
    };
    let policy = match o.policy {
        LossPolicy::ReuseLast => CoreLoss::ReuseLast,
        LossPolicy::ImuOnly => CoreLoss::ImuOnly,
    };
    Ok(FilterConfig { host, plan, variant, form: o.form, policy, gate: o.gate })
}

/// A run of the deployed filter.
#[derive(Debug, Clone)]
pub struct M3Run {
    /// k = 0 (x0) and one row after every step, as a states CSV holds them.
    pub rows: Vec<StateRow>,
    /// (k, state words) for k = 0 and after every step.
    pub states: Vec<(i64, State)>,
    /// The comparison lines (`qekf_core::filter::StateLine`), as the firmware prints them.
    pub lines: Vec<String>,
    pub reports: Vec<StepReport>,
    pub stats: RunStats,
    pub saturations: u64,
    /// The k of every step that ended past the plan's envelope (`RunStats::out_of_envelope`).
    pub out_of_envelope: Vec<i64>,
}

/// The deployed filter over `trace`, its hot spots on `hot`.
pub fn run<H: HotSpots>(setup: &Setup, trace: &Trace, plan: PlanWords, o: &M3Options, hot: H, mut progress: impl FnMut(usize)) -> Result<M3Run> {
    let cfg = filter_config(setup, plan, o)?;
    let x0 = filter::state_from_f64(&setup.filter.x0.into()).map_err(|e| anyhow::anyhow!("x0 does not fit the M3's formats: {e}"))?;
    let mut f = Filter::with_hot_spots(cfg, x0, hot).map_err(|e| anyhow::anyhow!("the M3 filter: {e}"))?;
    let inputs = samples(trace)?;
    let Some(&(k0, s0)) = inputs.first() else { bail!("{}: no samples", trace.source.display()) };
    f.initialise(&s0);
    let mut run = M3Run {
        rows: vec![state_row(k0, &f.x, &f.p_diag(), &plan)],
        states: vec![(k0, f.x)],
        lines: vec![f.line(k0, None).to_string()],
        reports: Vec::new(),
        stats: RunStats::default(),
        saturations: 0,
        out_of_envelope: Vec::new(),
    };
    for (i, (k, s)) in inputs[1..].iter().enumerate() {
        let before = f.stats.out_of_envelope;
        let r = f.step(s);
        if f.stats.out_of_envelope > before {
            run.out_of_envelope.push(*k);
        }
        if let filter::Outcome::Device(e) = r.outcome {
            bail!("k = {k}: the coprocessor failed: {e}");
        }
        run.rows.push(state_row(*k, &f.x, &f.p_diag(), &plan));
        run.states.push((*k, f.x));
        run.lines.push(f.line(*k, Some(&r)).to_string());
        run.reports.push(r);
        progress(i + 1);
    }
    run.stats = f.stats;
    run.saturations = f.saturations();
    Ok(run)
}

/// A states-CSV row from the words: x in its host formats, P_ii = P~_ii 4^e_i.
pub fn state_row(k: i64, x: &State, p_diag: &[i64; N_STATE], plan: &PlanWords) -> StateRow {
    let p = plan.formats[qekf_core::program::Buf::P as usize];
    StateRow {
        k,
        x: StateVec::from_fn(|i, _| filter::state_value(x, i)),
        p_diag: StateVec::from_fn(|i, _| QFormat { word_bits: 64, frac_bits: p.frac_bits - 2 * plan.state_exp[i] }.to_f64(p_diag[i])),
    }
}

/// Reads a `state,` line (`qekf_core::filter::StateLine`) back into a states-CSV row.
pub fn parse_state_line(line: &str, plan: &PlanWords) -> Result<StateRow> {
    let f: Vec<&str> = line.trim().split(',').collect();
    if f.len() != 6 + 2 * N_STATE || f[0] != "state" {
        bail!("not a state line ({} fields, want {}): {line:?}", f.len(), 6 + 2 * N_STATE);
    }
    let k: i64 = f[1].parse().with_context(|| format!("k in {line:?}"))?;
    let mut x: State = [0; N_STATE];
    let mut p = [0i64; N_STATE];
    for i in 0..N_STATE {
        x[i] = f[6 + i].parse().with_context(|| format!("x{i} in the state line of k = {k}"))?;
        p[i] = f[6 + N_STATE + i].parse().with_context(|| format!("P~{i},{i} in the state line of k = {k}"))?;
    }
    Ok(state_row(k, &x, &p, plan))
}
