//! The scaling plan: how real quantities become fixed-point words, in ONE typed value that the
//! model and the hardware generator both consume.
//!
//! Two transformations, exact in real arithmetic, remove the dynamic range `ALGORITHM.md`
//! describes (pixel-scale camera rows, 1e-5 covariances):
//! - **state scaling** x~ = D^-1 x with D = diag(2^e_i), e_i = ceil(log2 sqrt(max P_ii)) over a
//!   calibration, so every P~_ii <= 1 after a step and, by Cauchy-Schwarz, every |P~_ij| <= 1
//!   (P's format, from its calibrated range, also holds the larger predicted P~);
//! - **whitening** of the measurement rows, W = diag(2^-k_r) R^-1/2: H~ = W C D,
//!   nu~ = W (z - h), R~ = diag(4^-k_r), with the measurement exponents
//!   k_r = ceil(log2 sqrt(max S~_rr / max_q max S~_qq)) <= 0 (`Scaling::meas_exp`) of the rows
//!   whitened by R^-1/2 alone: they scale the IMU's rows up until their S~_rr reach the
//!   camera's, so that S's one binary point serves both blocks (whitened by R^-1/2 alone the
//!   camera's S~_rr reach ~7e4, the IMU's 1-5: the IMU block had a few fraction bits).
//!
//! Then each buffer of the program gets its own binary point: F = W_bits - 1 - ceil(log2 max)
//! - margin, from the largest magnitude the f64 program writes to it on the calibration trace
//! (and never fewer integer bits than its structural bound, e.g. 2 for P~, which holds 1).
//! S keeps its wide range on purpose: past the envelope a clamped P~ (no correlations) gives
//! an S~ far above its calibrated maximum, and S's format must hold it for the filter to come
//! back (a plan that scaled S~_rr below 1 met the held-out set at W = 26 but failed every update
//! after an imu-only marker loss).

use std::collections::BTreeMap;
use std::fmt;

use qekf_core::plan::PlanWords;
use qekf_core::program::Arith as _;
use qekf_core::qformat::{QFormat, Rounding};

use super::arith::{F64Arith, FixedArith};
use super::engine::LeanEngine;
use super::program::{Buf, UpdateForm};
use crate::ekf::engine::{EngineError, Measurement};
use crate::ekf::model::StateVec;
use crate::ekf::{model::StateMat, CovarianceEngine, Filter, LossPolicy, Variant};
use crate::setup::Setup;
use crate::trace::Trace;
use crate::N_STATE;
use qekf_core::gate::Thresholds;
use qekf_core::program::{A_STRUCTURE, H_STRUCTURE, N_MEAS};

/// The exact (real-arithmetic) change of units between the host and the program.
#[derive(Debug, Clone, PartialEq)]
pub struct Scaling {
    /// D = diag(2^state_exp).
    pub state_exp: [i32; N_STATE],
    /// Row r of the measurement is also scaled by `2^-meas_exp[r]` (after the whitening; <= 0:
    /// scaled up), so that every row's largest S~_rr is within a factor 4 of the largest
    /// row's: one binary point serves the IMU's and the camera's blocks of S (without it the
    /// camera block, ~7e4, leaves the IMU's ~1-5 a few fractional bits).
    pub meas_exp: [i32; N_MEAS],
    /// Whiten measurement rows by R^-1/2 (otherwise rows are passed unscaled).
    pub whiten: bool,
    /// Past the envelope (P~_ii > [`Scaling::p_limit`]) the fixed-point engines clamp P~_ii to
    /// this: the largest P_ii over the calibration in scaled units (in (p_limit / 4, p_limit];
    /// 1 for a scaling without a calibration).
    pub p_clamp: [f64; N_STATE],
    /// The extra state exponents of the plan (>= 0, part of `state_exp`): state i is scaled by
    /// 2^bump_i more than its largest P_ii needs, so P~_ii <= 4^-bump_i, which narrows the rows
    /// of M, G, K and T that the state would otherwise dominate, at the cost of P~'s
    /// resolution on that state. Chosen per envelope (`state_bump` in the envelope file,
    /// `qekf envelope --search-bump W`).
    pub state_bump: [i32; N_STATE],
}

impl Scaling {
    /// No scaling at all (the plain Q-format baseline).
    pub fn identity() -> Self {
        Scaling { state_exp: [0; N_STATE], meas_exp: [0; N_MEAS], whiten: false, p_clamp: [1.0; N_STATE], state_bump: [0; N_STATE] }
    }

    /// The largest P~_ii of the envelope's scaling, 4^-bump_i (1 without a bump): a step that
    /// ends with P~_ii above it has taken state i past its calibrated maximum P_ii (by less
    /// than a factor 4), i.e. out of the envelope.
    pub fn p_limit(&self, i: usize) -> f64 {
        4f64.powi(-self.state_bump[i])
    }

    pub fn state_scale(&self, i: usize) -> f64 {
        2f64.powi(self.state_exp[i])
    }

    /// The weight of measurement row r with variance `r_var`.
    pub fn row_weight(&self, r: usize, r_var: f64) -> f64 {
        let e = 2f64.powi(-self.meas_exp[r]);
        if self.whiten {
            e / r_var.sqrt()
        } else {
            e
        }
    }
}

/// One host input of the program, in scaled units: its buffer, its element, its value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input {
    A(usize, usize, f64),
    Q(usize, f64),
    H(usize, usize, f64),
    R(usize, f64),
    Nu(usize, f64),
}

impl Input {
    pub fn buf(&self) -> Buf {
        match self {
            Input::A(..) => Buf::A,
            Input::Q(..) => Buf::Q,
            Input::H(r, ..) => qekf_core::program::h_buf(*r),
            Input::R(..) => Buf::R,
            Input::Nu(..) => Buf::Nu,
        }
    }
    pub fn value(&self) -> f64 {
        match *self {
            Input::A(_, _, v) | Input::H(_, _, v) | Input::Q(_, v) | Input::R(_, v) | Input::Nu(_, v) => v,
        }
    }
}

impl Scaling {
    /// Checks A and Q and hands over A~ = D^-1 A D (on [`A_STRUCTURE`]) and Q~ = D^-1 Q D^-1:
    /// the host share of a prediction, the same for every engine and for the driver.
    pub fn predict_inputs(&self, a: &StateMat, q_diag: &StateVec, mut put: impl FnMut(Input) -> Result<(), EngineError>) -> Result<(), EngineError> {
        if !a.iter().chain(q_diag.iter()).all(|v| v.is_finite()) {
            return Err(EngineError::NonFinite("A or Q"));
        }
        for (i, cols) in A_STRUCTURE.iter().enumerate() {
            if let Some(j) = (0..N_STATE).find(|&j| a[(i, j)] != 0.0 && !cols.contains(&j)) {
                return Err(EngineError::Backend(format!("A[{i}][{j}] = {:e} is outside the static structure", a[(i, j)])));
            }
        }
        for (i, cols) in A_STRUCTURE.iter().enumerate() {
            for &j in cols.iter() {
                put(Input::A(i, j, a[(i, j)] * self.state_scale(j) / self.state_scale(i)))?;
            }
        }
        for i in 0..N_STATE {
            put(Input::Q(i, q_diag[i] / (self.state_scale(i) * self.state_scale(i))))?;
        }
        Ok(())
    }

    /// Checks a measurement and hands over H~ = W C D (on [`H_STRUCTURE`]), R~ = W R W and
    /// nu~ = W (z - h).
    pub fn update_inputs(&self, m: &Measurement, mut put: impl FnMut(Input) -> Result<(), EngineError>) -> Result<(), EngineError> {
        let rows = m.rows;
        if rows != 6 && rows != N_MEAS {
            return Err(EngineError::BadRows(rows));
        }
        let finite = m.c.rows(0, rows).iter().chain(m.innovation.rows(0, rows).iter()).chain(m.r_diag.rows(0, rows).iter()).all(|v| v.is_finite());
        if !finite {
            return Err(EngineError::NonFinite("C, z - h or R"));
        }
        if let Some(r) = (0..rows).find(|&r| m.r_diag[r] <= 0.0) {
            return Err(EngineError::Backend(format!("R[{r}] = {:e}: a measurement variance must be positive", m.r_diag[r])));
        }
        for (r, cols) in H_STRUCTURE.iter().enumerate().take(rows) {
            if let Some(j) = (0..N_STATE).find(|&j| m.c[(r, j)] != 0.0 && !cols.contains(&j)) {
                return Err(EngineError::Backend(format!("C[{r}][{j}] = {:e} is outside the static structure", m.c[(r, j)])));
            }
        }
        for (r, cols) in H_STRUCTURE.iter().enumerate().take(rows) {
            let w = self.row_weight(r, m.r_diag[r]);
            for &j in cols.iter() {
                put(Input::H(r, j, m.c[(r, j)] * w * self.state_scale(j)))?;
            }
            put(Input::R(r, m.r_diag[r] * w * w))?;
            put(Input::Nu(r, m.innovation[r] * w))?;
        }
        Ok(())
    }
}

/// Largest magnitudes the f64 program wrote to each buffer on a calibration trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Ranges {
    pub scaling: Scaling,
    pub max_abs: BTreeMap<Buf, f64>,
    /// Calibration trace (or envelope) it came from.
    pub source: String,
    /// The largest P_ii (unscaled, after a step) over the calibration: past it, P~_ii > 1 (out
    /// of the envelope).
    pub max_p_diag: [f64; N_STATE],
    /// The largest S~_rr per measurement row over the calibration, in the plan's units (with
    /// the measurement exponents; it bounds nu~ under the gate).
    pub s_diag_max: [f64; N_MEAS],
    /// The gate the calibration ran with (`None`: off).
    pub gate: Option<Thresholds>,
}

/// The bound |nu~_r| <= sqrt(tau_r S~_rr) of an accepted group, over every row: `None` if
/// some threshold is not finite (no bound) or no row was seen.
pub fn nu_bound(th: &Thresholds, s_diag_max: &[f64; N_MEAS]) -> Option<f64> {
    let mut bound = 0.0f64;
    for g in qekf_core::gate::GROUPS {
        let tau = th.for_kind(g.kind);
        for r in g.rows() {
            let v = (tau * s_diag_max[r]).sqrt();
            if !v.is_finite() {
                return None;
            }
            bound = bound.max(v);
        }
    }
    (bound > 0.0).then_some(bound)
}

/// The largest extra state exponent a plan takes ([`Scaling::state_bump`]; the M3's plan
/// words check the same bound).
pub use qekf_core::plan::MAX_STATE_BUMP;

/// Extra integer bits above the observed maximum (headroom for traces other than the
/// calibration one).
pub const DEFAULT_MARGIN_BITS: i32 = 1;

/// A complete plan: scaling, word length, rounding, and a [`QFormat`] per buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalingPlan {
    pub word_bits: u32,
    pub rounding: Rounding,
    pub margin_bits: i32,
    pub scaling: Scaling,
    /// Indexed by `Buf as usize`.
    pub formats: [QFormat; Buf::COUNT],
    pub ranges: Ranges,
}

/// One calibration run: a trace replayed under a loss policy.
#[derive(Debug, Clone, Copy)]
pub struct CalRun<'a> {
    pub trace: &'a Trace,
    pub policy: LossPolicy,
}

impl Ranges {
    /// Derives the scaling from the setup and one calibration trace replayed under `policy`
    /// with the innovation gate `gate`: [`Ranges::calibrate_runs`] on one run (what
    /// `--calibration F` does, with the replay's policy and gate).
    pub fn calibrate_with(setup: &Setup, trace: &Trace, policy: LossPolicy, gate: Option<Thresholds>, whiten: bool) -> Result<Ranges, String> {
        let r = Ranges::calibrate_runs(setup, &[CalRun { trace, policy }], gate, whiten, [0; N_STATE], || {})?;
        Ok(Ranges { source: trace.source.display().to_string(), ..r })
    }

    /// The checked-in ranges of the shipped envelope (`data/plan/ranges.toml`,
    /// [`crate::envelope`]): the default of every engine and command.
    pub fn shipped() -> anyhow::Result<Ranges> {
        crate::envelope::shipped()
    }

    /// [`Ranges::calibrate_with`] under `reuse-last` with the setup's gate. Only for tests whose
    /// plan needs to be some plan (the hardware's equivalence tests); commands use the shipped
    /// ranges ([`Ranges::shipped`]) or `calibrate_with` and the replay's policy.
    /// Panics if the f64 filter diverges on the trace (tests only).
    pub fn calibrate(setup: &Setup, trace: &Trace, whiten: bool) -> Ranges {
        Ranges::calibrate_with(setup, trace, LossPolicy::ReuseLast, Some(setup.gate), whiten).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Derives the scaling from the setup and a set of calibration runs (an operating envelope,
    /// [`crate::envelope`]), every run with the innovation gate `gate` (`None`: off):
    /// 1. the lean program in f64, unscaled (rows whitened by R^-1/2 alone), on every run gives
    ///    max P_ii (after every step) and max S~_rr over all of them, hence
    ///    the state exponents e_i = ceil(log2 sqrt(max P_ii)) + bump_i (so P~_ii <= 4^-bump_i on
    ///    every run: `bump` is the plan's extra state exponents, [`Scaling::state_bump`]) and
    ///    the measurement exponents k_r = ceil(log2 sqrt(max S~_rr / max_q max S~_qq)) (S does
    ///    not depend on the state scaling);
    /// 2. the lean program in f64 under that common scaling, in both update forms (K exists in
    ///    the published form only), on every run gives every buffer's largest magnitude.
    ///
    /// Structural bounds replace observed ranges where they exist: |P~_ij| <= 1 (Cauchy-Schwarz
    /// on P~_ii <= 1), and, with a gate of finite thresholds, |nu~_r| <= sqrt(tau_r max S~_rr):
    /// an accepted group has NIS <= tau and NIS >= nu~_r^2 / S~_rr, so a format that holds that
    /// bound (with the margin: twice it) turns every saturated nu~ word into a rejected group.
    /// `progress` is called once per replay (2 per run, plus 1 per run and form).
    /// A run whose f64 replay is not finite (the filter itself diverged on it) is an error
    /// naming it: an envelope must hold runs the f64 filter tracks.
    pub fn calibrate_runs(
        setup: &Setup,
        runs: &[CalRun],
        gate: Option<Thresholds>,
        whiten: bool,
        bump: [i32; N_STATE],
        progress: impl Fn() + Sync,
    ) -> Result<Ranges, String> {
        use rayon::prelude::*;
        if let Some(i) = (0..N_STATE).find(|&i| !(0..=MAX_STATE_BUMP).contains(&bump[i])) {
            return Err(format!("state_bump[{i}] = {}: must be in 0..={MAX_STATE_BUMP}", bump[i]));
        }
        let unscaled = Scaling { state_exp: [0; N_STATE], meas_exp: [0; N_MEAS], whiten, p_clamp: [1.0; N_STATE], state_bump: [0; N_STATE] };
        // Pass 1, unscaled: the largest P_ii after a step and the largest S~_rr (S~ = W C P C^T W
        // + W R W does not depend on the state scaling).
        let pass1: Vec<([f64; N_STATE], [f64; N_MEAS])> = runs
            .par_iter()
            .map(|run| {
                let eng = LeanEngine::new(F64Arith::default(), unscaled.clone(), UpdateForm::Symmetric, "calibration".into());
                let mut f = Filter::new(setup.clone(), Variant::Published, run.policy, eng).with_gate(gate);
                let mut max_p = [0.0f64; N_STATE];
                let mut s_diag = [0.0f64; N_MEAS];
                f.initialise(&run.trace.samples[0]);
                for s in &run.trace.samples[1..] {
                    let rep = f.step(s);
                    let p = f.engine.covariance();
                    for (i, m) in max_p.iter_mut().enumerate() {
                        *m = m.max(p[(i, i)]);
                    }
                    for (r, m) in s_diag.iter_mut().enumerate().take(rep.rows) {
                        *m = m.max(f.engine.mem.s[r][r].abs());
                    }
                }
                progress();
                (max_p, s_diag)
            })
            .collect();
        let mut max_p_diag = [0.0f64; N_STATE];
        let mut s_unscaled = [0.0f64; N_MEAS];
        for (run, (m, sd)) in runs.iter().zip(&pass1) {
            if let Some(i) = (0..N_STATE).find(|&i| !m[i].is_finite()) {
                return Err(format!(
                    "calibration run on {} ({:?}): P[{i}][{i}] is not finite (the f64 filter diverged on it)",
                    run.trace.source.display(),
                    run.policy
                ));
            }
            for i in 0..N_STATE {
                max_p_diag[i] = max_p_diag[i].max(m[i]);
            }
            for r in 0..N_MEAS {
                s_unscaled[r] = s_unscaled[r].max(sd[r]);
            }
        }
        let exp_of = |m: f64| if m > 0.0 && m.is_finite() { (m.sqrt().log2()).ceil() as i32 } else { 0 };
        let state_exp: [i32; N_STATE] = core::array::from_fn(|i| exp_of(max_p_diag[i]) + bump[i]);
        let s_top = s_unscaled.iter().copied().fold(0.0f64, f64::max);
        let meas_exp = if whiten { s_unscaled.map(|s| if s > 0.0 { exp_of(s / s_top) } else { 0 }) } else { [0; N_MEAS] };
        let limit = |i: usize| 4f64.powi(-bump[i]);
        let p_clamp = core::array::from_fn(|i| if max_p_diag[i] > 0.0 { (max_p_diag[i] / 4f64.powi(state_exp[i])).min(limit(i)) } else { limit(i) });
        let scaling = Scaling { state_exp, meas_exp, whiten, p_clamp, state_bump: bump };
        let jobs: Vec<(&CalRun, UpdateForm)> = runs.iter().flat_map(|r| [(r, UpdateForm::Symmetric), (r, UpdateForm::Published)]).collect();
        let seen: Vec<(BTreeMap<Buf, f64>, [f64; N_MEAS])> = jobs
            .par_iter()
            .map(|(run, form)| {
                let eng = LeanEngine::new(F64Arith::default(), scaling.clone(), *form, "calibration".into());
                let mut f = Filter::new(setup.clone(), Variant::Published, run.policy, eng).with_gate(gate);
                let mut s_diag = [0.0f64; N_MEAS];
                f.initialise(&run.trace.samples[0]);
                for s in &run.trace.samples[1..] {
                    let rep = f.step(s);
                    for (r, m) in s_diag.iter_mut().enumerate().take(rep.rows) {
                        *m = m.max(f.engine.mem.s[r][r].abs());
                    }
                }
                progress();
                (f.engine.arith.ranges.clone(), s_diag)
            })
            .collect();
        let mut max_abs: BTreeMap<Buf, f64> = BTreeMap::new();
        let mut s_diag_max = [0.0f64; N_MEAS];
        for (ranges, s_diag) in &seen {
            for (b, m) in ranges {
                let e = max_abs.entry(*b).or_insert(0.0);
                *e = e.max(*m);
            }
            for r in 0..N_MEAS {
                s_diag_max[r] = s_diag_max[r].max(s_diag[r]);
            }
        }
        // Structural bounds: |P~_ij| <= max P~_ii <= 1 by construction.
        let p = max_abs.entry(Buf::P).or_insert(0.0);
        *p = p.max(1.0);
        if let Some(bound) = gate.and_then(|th| nu_bound(&th, &s_diag_max)) {
            max_abs.insert(Buf::Nu, bound);
        }
        if let Some((b, m)) = max_abs.iter().find(|(_, m)| !m.is_finite()) {
            return Err(format!("calibration: the range of buffer {} is {m} (not finite)", b.name()));
        }
        let source = format!("{} calibration runs", runs.len());
        Ok(Ranges { scaling, max_abs, source, max_p_diag, s_diag_max, gate })
    }

    /// Integer bits (including sign) that buffer `b` needs: 1 + ceil(log2 max) + margin.
    pub fn int_bits(&self, b: Buf, margin: i32) -> i32 {
        let m = self.max_abs.get(&b).copied().unwrap_or(0.0);
        let top = if m > 0.0 { m.log2().floor() as i32 + 1 } else { -8 };
        1 + top + margin
    }

    /// The plan for one word length.
    pub fn plan(&self, word_bits: u32, rounding: Rounding, margin_bits: i32) -> Result<ScalingPlan, String> {
        let mut formats = [QFormat { word_bits, frac_bits: 0 }; Buf::COUNT];
        for b in Buf::ALL {
            let frac = word_bits as i32 - self.int_bits(b, margin_bits);
            formats[b as usize] = QFormat::new(word_bits, frac).map_err(|e| format!("buffer {}: {e}", b.name()))?;
        }
        Ok(ScalingPlan { word_bits, rounding, margin_bits, scaling: self.scaling.clone(), formats, ranges: self.clone() })
    }
}

impl ScalingPlan {
    /// The bit-exact arithmetic of this plan.
    pub fn arith(&self) -> FixedArith {
        FixedArith::new(self.formats, self.rounding)
    }

    /// What the coprocessor and the M3 driver need of this plan (`no_std`).
    pub fn words(&self) -> PlanWords {
        // The clamp words as the fixed-point engines write them (`LeanEngine::end_step`).
        let mut q = self.arith();
        let p_clamp = std::array::from_fn(|i| q.input(Buf::P, self.scaling.p_clamp[i]));
        PlanWords {
            word_bits: self.word_bits,
            rounding: self.rounding,
            formats: self.formats,
            state_exp: self.scaling.state_exp,
            meas_exp: self.scaling.meas_exp,
            whiten: self.scaling.whiten,
            state_bump: self.scaling.state_bump,
            p_clamp,
        }
    }

    /// Rust source defining `pub const PLAN: PlanWords` (`qekf plan --emit-rust F`; the
    /// firmware's `src/plan_generated.rs`). Deterministic: it names the calibration trace by
    /// file name only.
    pub fn emit_rust(&self) -> String {
        use std::fmt::Write as _;
        let w = self.words();
        let cal =
            std::path::Path::new(&self.ranges.source).file_name().map_or_else(|| self.ranges.source.clone(), |n| n.to_string_lossy().into_owned());
        let mut s = String::new();
        let _ = writeln!(s, "// Generated by `qekf plan --emit-rust` (src/qmodel/plan.rs): the scaling plan at W = {} bits,", w.word_bits);
        let _ = writeln!(
            s,
            "// rounding {:?}, margin {} bits, {}, calibrated on {cal}.",
            w.rounding,
            self.margin_bits,
            if w.whiten { "rows whitened" } else { "rows unscaled" }
        );
        let _ = writeln!(s, "// Do not edit: tests/firmware_filter.rs regenerates it and fails if this file differs.");
        let _ = writeln!(s);
        let _ = writeln!(s, "use qekf_core::plan::PlanWords;");
        let _ = writeln!(s, "use qekf_core::qformat::{{QFormat, Rounding}};");
        let _ = writeln!(s);
        let _ = writeln!(s, "pub const PLAN: PlanWords = PlanWords {{");
        let _ = writeln!(s, "    word_bits: {},", w.word_bits);
        let _ = writeln!(s, "    rounding: Rounding::{:?},", w.rounding);
        let _ = writeln!(s, "    formats: [");
        for b in Buf::ALL {
            let q = w.formats[b as usize];
            let _ = writeln!(s, "        QFormat {{ word_bits: {}, frac_bits: {} }}, // {}", q.word_bits, q.frac_bits, b.name());
        }
        let _ = writeln!(s, "    ],");
        let exps: Vec<String> = w.state_exp.iter().map(|e| e.to_string()).collect();
        let _ = writeln!(s, "    state_exp: [{}],", exps.join(", "));
        let mexps: Vec<String> = w.meas_exp.iter().map(|e| e.to_string()).collect();
        let _ = writeln!(s, "    meas_exp: [{}],", mexps.join(", "));
        let _ = writeln!(s, "    whiten: {},", w.whiten);
        let bumps: Vec<String> = w.state_bump.iter().map(|e| e.to_string()).collect();
        let _ = writeln!(s, "    state_bump: [{}],", bumps.join(", "));
        let clamps: Vec<String> = w.p_clamp.iter().map(|e| e.to_string()).collect();
        let _ = writeln!(s, "    p_clamp: [{}],", clamps.join(", "));
        let _ = writeln!(s, "}};");
        s
    }
}

impl fmt::Display for ScalingPlan {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "scaling plan: W = {} bits, rounding {:?}, margin {} bits, calibrated on {}",
            self.word_bits, self.rounding, self.margin_bits, self.ranges.source
        )?;
        writeln!(f, "  state scaling D = diag(2^e): e = {:?}", self.scaling.state_exp)?;
        writeln!(
            f,
            "  measurement rows: {}; then by 2^-k: k = {:?}",
            if self.scaling.whiten { "whitened by R^-1/2" } else { "unscaled" },
            self.scaling.meas_exp
        )?;
        writeln!(f, "  {:<6} {:>12} {:>10} {:>14}", "buffer", "max |v|", "format", "resolution")?;
        for b in Buf::ALL {
            let q = self.formats[b as usize];
            let m = self.ranges.max_abs.get(&b).copied().unwrap_or(0.0);
            let note = if b == Buf::InvD { "  (mantissa; each pivot has its own exponent)" } else { "" };
            writeln!(
                f,
                "  {:<6} {:>12.3e} {:>10} {:>14.3e}{note}",
                b.name(),
                m,
                format!("Q{}.{}", q.word_bits as i32 - q.frac_bits, q.frac_bits),
                q.resolution()
            )?;
        }
        Ok(())
    }
}
