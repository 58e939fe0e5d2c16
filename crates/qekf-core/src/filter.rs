//! The complete EKF step in fixed point, for the Cortex-M3 without FPU and without a
//! coprocessor (`no_std`, no allocation, integers only on the per-step path).
//!
//! A step is the f64 filter's (`qekf::ekf::filter`, `ALGORITHM.md`) with every quantity a word:
//!
//! 1. host share ([`crate::host`]): f(x) and A at x, then q <- q / |q|;
//! 2. scaling: A~ = D^-1 A D into the program's A buffer (Q~ = D^-1 Qx D^-1 is constant and
//!    written once), then the hot spot P~ <- A~ P~ A~^T + Q~ ([`program::predict`] on
//!    [`FixedArith`], the bit-exact datapath: what the M3 runs when no coprocessor is present);
//! 3. inputs under the loss policy ([`LossPolicy`], as `qekf::ekf::LossPolicy`);
//! 4. host share: h(x), C and z - h over 6 or 14 rows;
//! 5. scaling: H~ = W C D, nu~ = W (z - h) (R~ = W R W is constant and written once), then the
//!    hot spots M, S ([`program::innovation`]), the innovation gate ([`program::gate`], when
//!    [`FilterConfig::gate`] is on), Cholesky, solves and the update ([`program::finish`]);
//! 6. scaling and host share: x <- x + D dx~, q <- q / |q|.
//!
//! A Cholesky pivot that is not positive in the working precision leaves P~ as predicted (the
//! program writes P~ only after the factorisation), the step keeps the predicted state, and
//! the failure is counted ([`RunStats::cholesky_failures`]), as the f64 filter does. A host
//! share value outside its format ([`HostError`]) is counted too ([`RunStats::host_failures`]):
//! the step keeps the state it had reached (the previous one if f failed, the predicted one
//! otherwise).
//!
//! # Conversions (every one a single `qformat` requantize of an exact integer)
//!
//! Write F(X) for the fraction bits of X's format, e_i for the state exponents (D = diag(2^e))
//! and w_r = m_r 2^-F_w(r) for the whitening weight of row r ([`Weight`]):
//!
//! | word | exact integer | its fraction bits | into |
//! | --- | --- | --- | --- |
//! | A~_ij = A_ij 2^(e_j - e_i) | A_ij | F(host A) + e_i - e_j | plan A (shift only) |
//! | Q~_i = Qx_i 2^(-2 e_i) | Qx_i | 62 + 2 e_i | plan Q (shift only, once) |
//! | H~_rj = w_r C_rj 2^e_j | m_r C_rj (`i64`) | F_w(r) + F(C row r) - e_j | plan H (the IMU's rows) or H_cam (the camera's) |
//! | nu~_r = w_r (z - h)_r | m_r (z - h)_r (`i64`) | F_w(r) + F(h row r) | plan nu |
//! | R~_r = w_r^2 Qz_r | m_r^2 Qz_r (`i128`) | 2 F_w(r) + 62 | plan R (once) |
//! | x_i + D dx~_i | x_i 2^a + dx~_i 2^b (`i64`) | max(F(x_i), F(dx) - e_i) | host state, nearest |
//!
//! Buffer words round with the plan's rounding and saturate (counted per buffer in
//! `arith.stats`, as the datapath's own write-backs); the state rounds to nearest and an
//! overflow is a [`HostError`]. The shift of every word is worked out once, when the filter is
//! built (formats, state exponents and weights are fixed), and words of at most 30 bits take
//! [`crate::scaled::Narrow`] (32-bit halves, the same words); the words of A~ and H~ that are
//! the same at every state (A~'s diagonal and identity blocks, H~'s bias columns) are
//! written once, their saturations still counted every step. The weights are derived once, from the host's Qz words, by
//! integer square root and reciprocal: `s_r = floor sqrt(Qz_r)` in Q2.62, then
//! `m_r = floor(2^(62 + F_w) / s_r)` normalised to (2^29, 2^30], so w_r is within 2^-29
//! (relative) of Qz_r^-1/2. Without whitening w_r = 1.
//!
//! # Inputs
//!
//! [`Sample`] holds one sample in host formats; [`InputScale::sample`] builds it from the
//! sensor packets ([`ImuSample`] counts times the sensitivity, rounded to nearest once;
//! marker pixels exact). A marker set counts as complete when all four markers are seen and
//! every coordinate fits [`host::PIXEL`] (below 2048 px).
//!
//! # Cost on the Cortex-M3 (QEMU mps2-an385, exact instruction counts, W = 26, 14 rows)
//!
//! Per step, mean over the vendored trace (`firmware/`, [`Phase`], measured with
//! `sim/qemu/run-firmware.sh`): host share ~8.0k instructions (~36.6k before the fast path of
//! `crate::lean`, ~15.1k before the in-place linearisation, prediction and correction and the
//! division-free normalisation, ~8.6k before J(q, u) as straight code and the normalisation's
//! Newton steps), scaling ~3.6k (~22.2k before `crate::scaled`, ~17.0k before the per-plan
//! tables and the constant words written once, ~4.3k before a loop per kind of row of H~), so
//! ~11.6k together; hot spots on [`Software`] ~213k (14,222 MACs, ~15 instructions per MAC
//! all-in: `crate::kernels`) and the gate's integer decision ~69k (`crate::gate`, on the
//! words), so the whole software step is ~0.295M (`qekf cosim --engine software`; ~0.225M with
//! the gate off), against ~6.7M for the published soft-float double step. With the coprocessor
//! (`qekf_driver::CoprocHotSpots`) the step is ~0.09M cycles, of which ~15.2k instructions are
//! the host share, the scaling and the driver together, ~0.56k of them the envelope check
//! (`qekf cosim`: README). The
//! per-step path uses no `f64` but the gate's NIS values and their comparison with the
//! thresholds (a few operations per group: the decision reads the S and nu words as integers,
//! `gate::decide_words`), and `program::update`'s error value on a Cholesky failure
//! (`ProgramError::value`).

use core::fmt;

use crate::datapath::{FixedArith, Recip};
use crate::gate::{Decision, GateCounts, Thresholds};
use crate::host::{self, HostConfig, HostError, Linearisation, State, Variant, IMU_ROWS};
use crate::plan::{PlanError, PlanWords};
use crate::program::{self, h_buf, Buf, MacCounts, Memory, ProgramError, UpdateForm, A_STRUCTURE, H_STRUCTURE, N_MEAS, N_STATE};
use crate::protocol::{ImuSample, ImuScale, MarkerSet};
use crate::qformat::{recip_floor, requantize, requantize_i64, sqrt_floor, Overflow, QFormat, Rounding};
use crate::scaled::{Narrow, Target};

/// What the filter does when input is lost (as `qekf::ekf::LossPolicy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum LossPolicy {
    /// The paper's: a missing IMU sample reuses the previous one; if any marker is lost the
    /// previous complete marker set is reused; before any complete set, IMU rows only.
    #[default]
    ReuseLast,
    /// A missing IMU sample reuses the previous one; whenever any marker is lost, the update
    /// uses the 6 IMU rows only.
    ImuOnly,
}

/// Where an input of a step came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    Fresh,
    Reused,
    Absent,
}

impl Source {
    fn tag(self) -> char {
        match self {
            Source::Fresh => 'f',
            Source::Reused => 'r',
            Source::Absent => '-',
        }
    }
}

/// How a step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Predicted and updated.
    Updated,
    /// No IMU sample has ever been seen: predicted only.
    NoImu,
    /// The Cholesky pivot (0-based row of S) was not positive: the predicted state is kept.
    CholeskyFailed { pivot: usize },
    /// A host-share value left its format: the step keeps the state it had reached.
    Host(HostError),
    /// The hot spots' device (a coprocessor or its bus) failed ([`HotSpotError::Device`]): the
    /// step keeps the previous state if the prediction could not start, the predicted one if
    /// the update failed. Recoverable only as far as the device is.
    Device(&'static str),
}

/// What happened in one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepReport {
    pub imu: Source,
    pub camera: Source,
    /// Measurement rows handed to the update (0 when none ran).
    pub rows: usize,
    pub outcome: Outcome,
}

/// Counters over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RunStats {
    pub steps: usize,
    pub imu_reused: usize,
    pub imu_absent: usize,
    pub camera_reused: usize,
    pub camera_absent: usize,
    pub cholesky_failures: usize,
    pub host_failures: usize,
    /// Steps whose hot spots' device failed ([`Outcome::Device`]).
    pub device_errors: usize,
    /// Measurement groups the innovation gate rejected, by kind.
    pub gate: GateCounts,
    /// Steps that ended past the plan's envelope ([`Filter::step`]: a P~_ii above its limit,
    /// a saturation of any word but nu~, or an accumulator overflow), P~ clamped back.
    pub out_of_envelope: usize,
}

/// One sample's inputs in host formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Sample {
    /// Gyro (in [`host::RATE`]) then accelerometer (in [`host::ACCEL`]); `None`: lost.
    pub imu: Option<[i32; IMU_ROWS]>,
    /// Pixels (u, v) of the four markers in [`host::PIXEL`]; `None`: some marker lost.
    pub markers: Option<[[i32; 2]; 4]>,
}

/// A positive constant `mantissa * 2^-frac_bits` with a normalised mantissa.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Weight {
    pub mantissa: i64,
    pub frac_bits: i32,
}

impl Weight {
    /// 1, as a 31-bit mantissa.
    pub const ONE: Weight = Weight { mantissa: 1 << 30, frac_bits: 30 };

    /// `v > 0` with a mantissa in [2^(bits - 2), 2^(bits - 1)) (nearest; start-up only).
    fn from_f64(v: f64, bits: u32) -> Option<Weight> {
        if v.is_nan() || v <= 0.0 {
            return None;
        }
        // The largest F at which v still fits `bits` bits: its mantissa is then normalised.
        (crate::qformat::MIN_FRAC_BITS..=crate::qformat::MAX_FRAC_BITS).rev().find_map(|f| {
            let fmt = QFormat::new(bits, f).ok()?;
            match fmt.from_f64(v, Rounding::Nearest) {
                Ok((m, false)) if m > 0 => Some(Weight { mantissa: m, frac_bits: f }),
                _ => None,
            }
        })
    }
}

/// Sensor counts to host words: the IMU sensitivities as 48-bit words (start-up).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct InputScale {
    /// rad/s per LSB.
    pub gyro: Weight,
    /// m/s^2 per LSB.
    pub acc: Weight,
}

/// Bits of the sensitivity words: an `i16` count times one is exact in an `i64`.
const SCALE_BITS: u32 = 48;

impl InputScale {
    /// The sensitivities of `scale` rounded to 47 significant bits; an error unless every
    /// `i16` count converts into its host format.
    pub fn new(scale: &ImuScale) -> Result<InputScale, HostError> {
        let w = |v: f64, what| Weight::from_f64(v, SCALE_BITS).ok_or(HostError::Config(what));
        let s = InputScale { gyro: w(scale.gyro_rad_s_per_lsb(), "gyro_lsb_dps")?, acc: w(scale.acc_m_s2_per_lsb(), "acc_lsb_mg")? };
        for c in [i16::MIN, i16::MAX] {
            s.count(c, s.gyro, host::RATE).ok_or(HostError::Config("gyro_lsb_dps"))?;
            s.count(c, s.acc, host::ACCEL).ok_or(HostError::Config("acc_lsb_mg"))?;
        }
        Ok(s)
    }

    fn count(&self, c: i16, k: Weight, to: QFormat) -> Option<i32> {
        let (raw, over) = requantize_i64(i64::from(c) * k.mantissa, k.frac_bits, to, Rounding::Nearest, Overflow::Saturate);
        (!over).then_some(raw as i32)
    }

    /// The host words of an IMU sample: gyro in [`host::RATE`], accelerometer in
    /// [`host::ACCEL`] (`new` checked that every count fits).
    pub fn imu(&self, s: &ImuSample) -> [i32; IMU_ROWS] {
        core::array::from_fn(|r| match r {
            0..=2 => self.count(s.gyro[r], self.gyro, host::RATE).unwrap_or(0),
            _ => self.count(s.acc[r - 3], self.acc, host::ACCEL).unwrap_or(0),
        })
    }

    /// The pixels of a complete marker set in [`host::PIXEL`], or `None` if a marker was not
    /// seen or a coordinate does not fit (>= 2048 px).
    pub fn markers(m: &MarkerSet) -> Option<[[i32; 2]; 4]> {
        let limit = 1u32 << (host::PIXEL.int_bits() - 1);
        let mut out = [[0; 2]; 4];
        for (i, (o, uv)) in out.iter_mut().zip(&m.uv).enumerate() {
            if !m.seen(i) || uv.iter().any(|&c| u32::from(c) >= limit) {
                return None;
            }
            *o = uv.map(|c| i32::from(c) << host::PIXEL.frac_bits);
        }
        Some(out)
    }

    /// One sample from its packets: the IMU sample (`None`: no IMU packet) and the marker set.
    pub fn sample(&self, imu: Option<&ImuSample>, markers: &MarkerSet) -> Sample {
        Sample { imu: imu.map(|s| self.imu(s)), markers: InputScale::markers(markers) }
    }
}

/// The state x0 in host formats (nearest; start-up).
pub fn state_from_f64(x: &[f64; N_STATE]) -> Result<State, HostError> {
    let mut out = [0; N_STATE];
    for (i, (o, &v)) in out.iter_mut().zip(x).enumerate() {
        match host::state_format(i).from_f64(v, Rounding::Nearest) {
            Ok((raw, false)) => *o = raw as i32,
            _ => return Err(HostError::Config("x0")),
        }
    }
    Ok(out)
}

/// The real value of state word `i` (reports only).
pub fn state_value(x: &State, i: usize) -> f64 {
    host::state_format(i).to_f64(x[i].into())
}

/// Everything a filter is built from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterConfig {
    pub host: HostConfig,
    pub plan: PlanWords,
    pub variant: Variant,
    pub form: UpdateForm,
    pub policy: LossPolicy,
    /// The innovation gate ([`crate::gate`]; `None`: off, the published filter), decided between
    /// the innovation and the rest of the update from the S and nu words, as every engine does.
    pub gate: Option<Thresholds>,
}

/// Why a filter cannot be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigError {
    Plan(PlanError),
    /// A measurement variance is zero (it cannot be whitened) or a constant does not fit.
    Host(HostError),
    /// The hot spots' device could not be loaded with the constant words.
    Device(&'static str),
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::Plan(e) => write!(f, "scaling plan: {e}"),
            ConfigError::Host(e) => write!(f, "{e}"),
            ConfigError::Device(e) => write!(f, "hot-spot device: {e}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ConfigError {}

/// The parts of a step, for instruction counts ([`Meter`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Phase {
    /// The host share: f, A, normalisation, the input policy, h, C, z - h.
    Host = 0,
    /// The conversions between host formats and the program's scaled buffers: A~, H~, nu~,
    /// x + D dx~ (what the coprocessor's driver does besides writing words).
    Scaling = 1,
    /// The hot spots ([`HotSpots`]): `program::predict` and the update on the fixed datapath,
    /// or a coprocessor's driver (its word transfers, commands and waits).
    HotSpots = 2,
}

impl Phase {
    pub const COUNT: usize = 3;
}

/// Runs the parts of a step; a meter may time them.
pub trait Meter {
    fn run<R>(&mut self, phase: Phase, f: impl FnOnce() -> R) -> R;
}

/// Runs every part as is.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoMeter;

impl Meter for NoMeter {
    fn run<R>(&mut self, _phase: Phase, f: impl FnOnce() -> R) -> R {
        f()
    }
}

/// Why the hot spots of a step did not complete.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HotSpotError {
    /// The Cholesky pivot (0-based row of S) was not positive: P~ is as predicted.
    NotPositiveDefinite { pivot: usize },
    /// The device (a coprocessor, its bus) failed; the text names how.
    Device(&'static str),
}

/// Where a step's hot spots run: [`Software`] (the bit-exact datapath on the M3 itself) or a
/// coprocessor behind its driver (`qekf_driver::CoprocHotSpots`). Both work on the filter's
/// [`Memory`]: A~ (in `mem.a`, on `A_STRUCTURE`) is there when [`HotSpots::predict`] is called,
/// H~ and nu~ (on `H_STRUCTURE`, the first `rows` rows) when [`HotSpots::update`] is, and
/// dx~ must be in `mem.dx` after it. Q~ and R~ are constant (`mem.q`, `mem.r`, written by
/// [`Filter::new`]); a device gets them, and P~0, once from [`HotSpots::load`], as it gets the
/// constant words of A~ and H~, which are in `mem.a` and `mem.h` then: of A~ only the words of
/// the first [`A_STATE_ROWS`] rows change after it.
///
/// An implementation must leave the same words as [`Software`] does (the coprocessor is
/// bit-exact to the datapath), so that a filter's states do not depend on where its hot spots
/// ran.
pub trait HotSpots {
    /// Once, before the first step: the constant words and P~0 from `mem`.
    fn load(&mut self, arith: &mut FixedArith, mem: &Memory<i64, Recip>) -> Result<(), HotSpotError>;
    /// Starts P~ <- A~ P~ A~^T + Q~. It may return before the prediction has finished: the
    /// host share runs meanwhile, and [`HotSpots::update`] or [`HotSpots::settle`] waits.
    fn predict(&mut self, arith: &mut FixedArith, mem: &mut Memory<i64, Recip>, macs: &mut MacCounts) -> Result<(), HotSpotError>;
    /// The update over `rows` rows, with the innovation gate (`program::gate`) between the
    /// innovation and the rest when `gate` is given; dx~ into `mem.dx`. A failing pivot leaves
    /// P~ as predicted.
    fn update(
        &mut self,
        arith: &mut FixedArith,
        mem: &mut Memory<i64, Recip>,
        rows: usize,
        form: UpdateForm,
        gate: Option<&Thresholds>,
        macs: &mut MacCounts,
    ) -> Result<Option<Decision>, HotSpotError>;
    /// Waits for a prediction still running (a step that ends without an update).
    fn settle(&mut self) -> Result<(), HotSpotError>;
    /// The envelope check at the end of every step: P~'s diagonal into `mem.p[i][i]` (a
    /// coprocessor reads it back in one batch; the software's is already there) and the
    /// states whose P~_ii is above `limit[i]`, one bit each. After it the diagonal is current
    /// for reports ([`Filter::line`]).
    fn check_p_diag(&mut self, mem: &mut Memory<i64, Recip>, limit: &[i64; N_STATE]) -> Result<u32, HotSpotError>;
    /// Row and column `i` of P~ from `mem` (`mem.p[i][j]` for j <= i, `mem.p[j][i]` for j > i)
    /// into the device: the envelope's clamp ([`Filter::step`]). The software's are already
    /// there.
    fn write_p_row(&mut self, mem: &Memory<i64, Recip>, i: usize) -> Result<(), HotSpotError>;
    /// Saturations and accumulator overflows the device counted (the software's are in the
    /// filter's `arith.stats`).
    fn device_saturations(&self) -> u64 {
        0
    }
}

/// The hot spots on the M3 itself: the hot-spot program on [`FixedArith`], the bit-exact
/// datapath (what the coprocessor computes, in software).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Software;

impl HotSpots for Software {
    fn load(&mut self, _arith: &mut FixedArith, _mem: &Memory<i64, Recip>) -> Result<(), HotSpotError> {
        Ok(())
    }
    fn predict(&mut self, arith: &mut FixedArith, mem: &mut Memory<i64, Recip>, macs: &mut MacCounts) -> Result<(), HotSpotError> {
        program::predict(arith, mem, macs);
        Ok(())
    }
    fn update(
        &mut self,
        arith: &mut FixedArith,
        mem: &mut Memory<i64, Recip>,
        rows: usize,
        form: UpdateForm,
        gate: Option<&Thresholds>,
        macs: &mut MacCounts,
    ) -> Result<Option<Decision>, HotSpotError> {
        program::innovation(arith, mem, rows, macs);
        let d = gate.map(|th| program::gate(arith, mem, rows, th, |_, _| {}));
        match program::finish(arith, mem, rows, form, macs) {
            Ok(()) => Ok(d),
            Err(ProgramError::NotPositiveDefinite { pivot, .. }) => Err(HotSpotError::NotPositiveDefinite { pivot }),
        }
    }
    fn settle(&mut self) -> Result<(), HotSpotError> {
        Ok(())
    }
    fn check_p_diag(&mut self, mem: &mut Memory<i64, Recip>, limit: &[i64; N_STATE]) -> Result<u32, HotSpotError> {
        Ok(past_limit(mem, limit))
    }
    fn write_p_row(&mut self, _mem: &Memory<i64, Recip>, _i: usize) -> Result<(), HotSpotError> {
        Ok(())
    }
}

/// The states whose P~_ii (in `mem`) is above `limit[i]`, one bit each
/// ([`HotSpots::check_p_diag`]).
pub fn past_limit(mem: &Memory<i64, Recip>, limit: &[i64; N_STATE]) -> u32 {
    let mut past = 0u32;
    for (i, (row, &l)) in mem.p.iter().zip(limit).enumerate() {
        past |= u32::from(row[i] > l) << i;
    }
    past
}

/// The filter: the state in host formats, P~ and the program's buffers in the plan's, and
/// where its hot spots run (`H`: [`Software`] unless a coprocessor is given).
///
/// `repr(C)`, the hot-spot backend last: the filter's own fields sit at the same offsets for
/// every backend, so the software and coprocessor firmware run the same host-share and scaling
/// code (the same instruction counts).
#[derive(Debug, Clone)]
#[repr(C)]
pub struct Filter<H: HotSpots = Software> {
    /// The configuration (fixed after construction: the conversions' tables are built from
    /// it).
    pub cfg: FilterConfig,
    pub x: State,
    /// The datapath (formats, rounding, saturation counts).
    pub arith: FixedArith,
    /// Whitening weight of each measurement row (fixed after construction, as `cfg`).
    pub weights: [Weight; N_MEAS],
    last_imu: Option<[i32; IMU_ROWS]>,
    last_markers: Option<[[i32; 2]; 4]>,
    pub stats: RunStats,
    /// The gate decision of the last step (`None`: no gated update ran).
    pub last_gate: Option<Decision>,
    /// The last step ended past the envelope (P~ clamped): the next update runs ungated.
    pub left_envelope: bool,
    /// `ImuOnly` past the envelope: the camera rows reuse the last complete marker set (as
    /// `ReuseLast` does) until a complete set arrives.
    degraded: bool,
    /// [`Filter::envelope_events`] when the step began (at the end of the last step that
    /// reached the device, or of the construction).
    events_at_step: u64,
    /// The envelope's limit on each P~_ii ([`PlanWords::p_limit_word`]).
    p_limit: [i64; N_STATE],
    /// h and C of the current step, built in place by the host share (its entries off
    /// `H_STRUCTURE` stay zero).
    lin: Linearisation,
    /// z - h of the current step.
    nu: [i32; N_MEAS],
    /// f(x) and A of the current step.
    x_pred: State,
    trans: host::Transition,
    /// The predicted state while the general path of x + D dx~ (which rounds, so cannot be
    /// undone exactly) runs.
    x_saved: State,
    /// The per-plan constants of the conversions.
    tables: Tables,
    /// Multiply-accumulates of the last step.
    pub macs: MacCounts,
    /// The program's memory; `mem.p` holds P~ (lower triangle).
    pub mem: Memory<i64, Recip>,
    /// Where the hot spots run.
    pub hot: H,
}

/// The state-dependent entries of one row of C: `H_STRUCTURE` less [`host::c_constant`]'s.
#[derive(Debug, Clone, Copy, Default)]
struct HRow {
    len: u8,
    col: [u8; N_STATE],
}

impl HRow {
    fn cols(&self) -> &[u8] {
        &self.col[..self.len.into()]
    }
}

/// The state-dependent columns of C by kind of row, as the fast path of the H~ conversion
/// walks them (constant indices); [`Tables::new`] takes that path only if they are the
/// rows' [`HRow`]s: gyro rows (published variant: omega; with the corrected one, none),
/// accelerometer rows (q, omega, alpha, a) and camera rows (q, p).
const GYRO_COLS: [usize; 3] = [4, 5, 6];
const ACC_COLS: [usize; 13] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 17, 18];
const CAM_COLS: [usize; 7] = [0, 1, 2, 3, 10, 11, 12];

/// The fast path's shifts of one buffer row: per word, `Narrow::hi_shift` of its shift if
/// every word of the row has one (`hi`: the row takes [`Narrow::mul_hi`] throughout), else
/// the [`Narrow::mul_code`] of its shift (each word takes its own path).
#[derive(Debug, Clone, Copy, Default)]
struct ShiftRow {
    hi: bool,
    k: [u8; N_STATE],
}

/// What the per-step conversions need, worked out once per filter (the formats, state
/// exponents and weights are fixed): the shift of every word, and whether the fast 32-bit
/// path ([`Narrow`]) applies to a buffer (words of at most 30 bits and every shift of the
/// buffer in `2..=62`; otherwise the buffer takes [`Target::convert`], the same words). The
/// constant words (A~'s diagonal and identity blocks, H~'s bias columns) are written once,
/// by [`Filter::with_hot_spots`]; their saturations (`*_const_sat`) still count every step,
/// as when they were rewritten.
#[derive(Debug, Clone)]
struct Tables {
    /// Shifts of A~'s quaternion rows (columns 0..7; the diagonal is constant).
    a_shift: [[u8; 7]; 4],
    a: Option<Narrow>,
    a_const_sat: u64,
    /// Per measurement row: its state-dependent entries.
    h_rows: [HRow; N_MEAS],
    /// The fast path's shifts of H~ (indexed by column) and nu~ (one word per row).
    h_shift: [ShiftRow; N_MEAS],
    nu_shift: [ShiftRow; N_MEAS],
    /// The fast path into H~ and nu~ (the gyro rows have state-dependent entries if
    /// `gyro_cols`).
    hn: Option<(Narrow, Narrow)>,
    gyro_cols: bool,
    /// Saturations of the constant H~ words, of the IMU's rows and the camera's (the constants
    /// are all in the IMU rows, which every update has, so the second is 0).
    h_const_sat: [u64; 2],
    /// The weights' mantissas (below 2^31).
    m: [i32; N_MEAS],
    /// x_i + dx~_i 2^k_i as one multiply-accumulate (2^k_i, k_i <= 30), when every state's
    /// dx~ has no more fraction bits than x (no rounding) and dx~ words fit 30 bits.
    dx_pow: Option<[i32; N_STATE]>,
}

/// The rows of A~ whose words depend on the state: the quaternion rows (Fw and Gq, off the
/// diagonal: [`host::Transition::q_rows`]). Every other word of A~ is constant, written once
/// (`a_constant`; a device gets them at [`HotSpots::load`]).
pub const A_STATE_ROWS: usize = 4;

/// The constant entry (i, j) of A (1 on the diagonal, Ts at (i, i + 3) of the omega, p and v
/// rows); `None` for the state-dependent ones (rows 0..4, columns 0..7 but the diagonal).
fn a_constant(ts: i32, i: usize, j: usize) -> Option<i32> {
    match i {
        0..=3 if j == i => Some(1 << host::A.frac_bits),
        0..=3 => None,
        _ => Some(host::Transition { ts, q_rows: [[0; 7]; 4] }.get(i, j)),
    }
}

/// Buffer word of an exact integer `v * 2^-from_frac`, counting a saturation.
fn to_buf(arith: &mut FixedArith, buf: Buf, v: i64, from_frac: i32) -> i64 {
    let (raw, over) = requantize_i64(v, from_frac, arith.fmt(buf), arith.rounding, Overflow::Saturate);
    if over {
        arith.stats.saturations[buf as usize] += 1;
    }
    raw
}

impl Filter<Software> {
    /// A filter at `x0` with P0 = 0 and the hot spots in software ([`Filter::with_hot_spots`]).
    pub fn new(cfg: FilterConfig, x0: State) -> Result<Filter, ConfigError> {
        Filter::with_hot_spots(cfg, x0, Software)
    }
}

impl<H: HotSpots> Filter<H> {
    /// A filter at `x0` with P0 = 0 whose hot spots run on `hot`. Checks the plan, derives the
    /// whitening weights, computes the constant Q~ and R~ and loads them (and P~0) into `hot`.
    pub fn with_hot_spots(cfg: FilterConfig, x0: State, hot: H) -> Result<Filter<H>, ConfigError> {
        cfg.plan.check().map_err(ConfigError::Plan)?;
        let mut weights = [Weight::ONE; N_MEAS];
        if cfg.plan.whiten {
            for (w, &qz) in weights.iter_mut().zip(&cfg.host.qz_diag) {
                *w = whitening_weight(qz).ok_or(ConfigError::Host(HostError::Config("qz_diag")))?;
            }
        }
        // The plan's measurement exponents: one more power of two per row.
        for (w, &e) in weights.iter_mut().zip(&cfg.plan.meas_exp) {
            w.frac_bits += e;
        }
        let mut f = Filter {
            cfg,
            x: x0,
            arith: cfg.plan.arith(),
            mem: Memory::default(),
            macs: MacCounts::default(),
            weights,
            last_imu: None,
            last_markers: None,
            stats: RunStats::default(),
            hot,
            last_gate: None,
            left_envelope: false,
            degraded: false,
            events_at_step: 0,
            p_limit: core::array::from_fn(|i| cfg.plan.p_limit_word(i)),
            lin: Linearisation { rows: 0, h: [0; N_MEAS], c: [[0; N_STATE]; N_MEAS] },
            nu: [0; N_MEAS],
            x_pred: x0,
            trans: host::Transition { ts: cfg.host.ts, q_rows: [[0; 7]; 4] },
            x_saved: x0,
            tables: Tables::new(&cfg, &weights),
        };
        f.write_constants();
        let rounding = f.arith.rounding;
        for i in 0..N_STATE {
            let e = cfg.plan.state_exp[i];
            f.mem.q[i] = to_buf(&mut f.arith, Buf::Q, cfg.host.qx_diag[i], host::VARIANCE.frac_bits + 2 * e);
        }
        for (r, w) in weights.iter().enumerate() {
            let v = i128::from(cfg.host.qz_diag[r]) * i128::from(w.mantissa) * i128::from(w.mantissa);
            let (raw, over) = requantize(v, host::VARIANCE.frac_bits + 2 * w.frac_bits, f.arith.fmt(Buf::R), rounding, Overflow::Saturate);
            if over {
                f.arith.stats.saturations[Buf::R as usize] += 1;
            }
            f.mem.r[r] = raw;
        }
        f.hot.load(&mut f.arith, &f.mem).map_err(|e| match e {
            HotSpotError::Device(d) => ConfigError::Device(d),
            HotSpotError::NotPositiveDefinite { .. } => ConfigError::Device("not positive definite at load"),
        })?;
        f.events_at_step = f.envelope_events();
        Ok(f)
    }

    /// Sample k = 0 only initialises: it provides the inputs that later lost samples reuse.
    pub fn initialise(&mut self, s: &Sample) {
        if let Some(imu) = s.imu {
            self.last_imu = Some(imu);
        }
        if let Some(m) = s.markers {
            self.last_markers = Some(m);
        }
    }

    /// One prediction and update with the sample's measurements.
    pub fn step(&mut self, s: &Sample) -> StepReport {
        self.step_metered(s, &mut NoMeter)
    }

    /// [`step`](Self::step), each part run through `meter`.
    ///
    /// Every step that reaches the device ends with the envelope check of the host model
    /// (`qekf::qmodel::LeanEngine::end_step`), on the same words: the step left the envelope if
    /// some P~_ii ended above its limit ([`PlanWords::p_limit_word`], read back from a
    /// coprocessor: 25 words), or a word other than nu~ saturated, or an accumulator
    /// overflowed. Then every such state i is clamped (P~_ii <- the plan's `p_clamp[i]`, the
    /// rest of row and column i <- 0, written to the device), the step is counted
    /// ([`RunStats::out_of_envelope`]), the next update runs ungated (the clamped P~ is too
    /// small to judge the data that brings the filter back) and, under `ImuOnly`, a step
    /// without the camera makes the following ones reuse the last complete marker set until
    /// a complete one arrives.
    pub fn step_metered<M: Meter>(&mut self, s: &Sample, meter: &mut M) -> StepReport {
        self.stats.steps += 1;
        self.last_gate = None;
        let mut r = self.step_inner(s, meter);
        // A step that ends without an update still ends its prediction.
        if !matches!(r.outcome, Outcome::Updated | Outcome::CholeskyFailed { .. } | Outcome::Device(_)) {
            if let Err(e) = meter.run(Phase::HotSpots, || self.hot.settle()) {
                return self.device_failure(e, r.imu, r.camera, r.rows);
            }
        }
        if let Outcome::Device(_) = r.outcome {
            return r;
        }
        let past = match meter.run(Phase::HotSpots, || self.hot.check_p_diag(&mut self.mem, &self.p_limit)) {
            Ok(past) => past,
            Err(e) => return self.device_failure(e, r.imu, r.camera, r.rows),
        };
        if past != 0 {
            meter.run(Phase::Host, || self.mem.clamp_p(past, |i| self.cfg.plan.p_clamp[i], 0));
            for i in (0..N_STATE).filter(|&i| past & (1 << i) != 0) {
                if let Err(e) = meter.run(Phase::HotSpots, || self.hot.write_p_row(&self.mem, i)) {
                    r = self.device_failure(e, r.imu, r.camera, r.rows);
                    break;
                }
            }
        }
        // The counters change only inside steps: this step's events are those since the end of
        // the last one.
        let events = self.envelope_events();
        self.left_envelope = past != 0 || events != self.events_at_step;
        self.events_at_step = events;
        if self.left_envelope {
            self.stats.out_of_envelope += 1;
            self.degraded |= self.cfg.policy == LossPolicy::ImuOnly && r.camera == Source::Absent;
        }
        r
    }

    /// Saturations of every word but nu~ (a saturated nu~ word belongs to a group the gate
    /// rejects, by the plan's bound on nu~) and accumulator overflows, host and device: events
    /// that only happen outside the envelope.
    pub fn envelope_events(&self) -> u64 {
        let st = &self.arith.stats;
        st.total_saturations() - st.saturations[Buf::Nu as usize] + st.acc_overflows + self.hot.device_saturations()
    }

    fn step_inner<M: Meter>(&mut self, s: &Sample, meter: &mut M) -> StepReport {
        // Prediction.
        if let Err(e) = meter.run(Phase::Host, || host::predict_into(&mut self.x_pred, &mut self.trans, &self.x, &self.cfg.host)) {
            return self.host_failure(e, Source::Absent, Source::Absent, 0);
        }
        meter.run(Phase::Scaling, || self.write_transition());
        let started = meter.run(Phase::HotSpots, || {
            self.macs = MacCounts::default();
            self.hot.predict(&mut self.arith, &mut self.mem, &mut self.macs)
        });
        if let Err(e) = started {
            return self.device_failure(e, Source::Absent, Source::Absent, 0);
        }
        self.x = self.x_pred;

        // Inputs, h, C and z - h (while a coprocessor propagates P~).
        let prepared = meter.run(Phase::Host, || self.prepare(s));
        let (imu, camera) = match prepared {
            Prepared::Update { imu, camera } => (imu, camera),
            Prepared::NoImu { imu, camera } => return StepReport { imu, camera, rows: 0, outcome: Outcome::NoImu },
            Prepared::Failed { e, imu, camera } => return self.host_failure(e, imu, camera, 0),
        };
        let rows = self.lin.rows;

        // Update.
        meter.run(Phase::Scaling, || self.write_measurement());
        // The step after one that left the envelope runs ungated ([`Filter::step_metered`]).
        let gate = if self.left_envelope { None } else { self.cfg.gate };
        let res = meter.run(Phase::HotSpots, || self.hot.update(&mut self.arith, &mut self.mem, rows, self.cfg.form, gate.as_ref(), &mut self.macs));
        match res {
            Ok(d) => {
                if let Some(d) = &d {
                    self.stats.gate.add(d);
                }
                self.last_gate = d;
            }
            Err(HotSpotError::NotPositiveDefinite { pivot }) => {
                self.stats.cholesky_failures += 1;
                return StepReport { imu, camera, rows, outcome: Outcome::CholeskyFailed { pivot } };
            }
            Err(e) => return self.device_failure(e, imu, camera, rows),
        }
        // x + D dx~ and q / |q| in place; on an error the state is the predicted one.
        let corrected = meter
            .run(Phase::Scaling, || self.correct())
            .and_then(|()| meter.run(Phase::Host, || host::normalise_quaternion(&mut self.x)).inspect_err(|_| self.uncorrect(N_STATE)));
        match corrected {
            Ok(()) => StepReport { imu, camera, rows, outcome: Outcome::Updated },
            Err(e) => self.host_failure(e, imu, camera, rows),
        }
    }

    fn device_failure(&mut self, e: HotSpotError, imu: Source, camera: Source, rows: usize) -> StepReport {
        let what = match e {
            HotSpotError::Device(d) => d,
            HotSpotError::NotPositiveDefinite { .. } => "not positive definite",
        };
        self.stats.device_errors += 1;
        StepReport { imu, camera, rows, outcome: Outcome::Device(what) }
    }

    fn host_failure(&mut self, e: HostError, imu: Source, camera: Source, rows: usize) -> StepReport {
        self.stats.host_failures += 1;
        StepReport { imu, camera, rows, outcome: Outcome::Host(e) }
    }

    /// The constant words of A~ and H~ (once: the per-step conversions skip them).
    fn write_constants(&mut self) {
        let (fa, e, ts) = (host::A.frac_bits, &self.cfg.plan.state_exp, self.cfg.host.ts);
        let t = Target::new(self.arith.fmt(Buf::A), self.arith.rounding);
        for (i, cols) in A_STRUCTURE.iter().enumerate() {
            for &j in cols.iter() {
                if let Some(v) = a_constant(ts, i, j) {
                    self.mem.a[i][j] = t.convert(v.into(), fa + e[i] - e[j] - t.to.frac_bits).0;
                }
            }
        }
        for (r, cols) in H_STRUCTURE.iter().enumerate() {
            let th = Target::new(self.arith.fmt(h_buf(r)), self.arith.rounding);
            let w = self.weights[r];
            let s = w.frac_bits + host::c_format(r).frac_bits - th.to.frac_bits;
            for &j in cols.iter() {
                if let Some(c) = host::c_constant(&self.cfg.host, self.cfg.variant, r, j) {
                    self.mem.h[r][j] = th.convert(w.mantissa * i64::from(c), s - e[j]).0;
                }
            }
        }
    }

    /// A~ = D^-1 A D on A's structure: the state-dependent entries (quaternion rows, off the
    /// diagonal); the constant ones are in place since [`Filter::with_hot_spots`].
    fn write_transition(&mut self) {
        let (tb, a) = (&self.tables, &self.trans);
        let sat = tb.a_const_sat
            + match (tb.a, self.arith.rounding) {
                (Some(n), Rounding::Nearest) => a_fast::<true>(&mut self.mem.a, &n, &tb.a_shift, a),
                (Some(n), Rounding::Truncate) => a_fast::<false>(&mut self.mem.a, &n, &tb.a_shift, a),
                (None, _) => {
                    let (fa, e) = (host::A.frac_bits, &self.cfg.plan.state_exp);
                    let t = Target::new(self.arith.fmt(Buf::A), self.arith.rounding);
                    let mut sat = 0;
                    for (i, row) in a.q_rows.iter().enumerate() {
                        for (j, &v) in row.iter().enumerate().filter(|&(j, _)| j != i) {
                            let (raw, over) = t.convert(v.into(), fa + e[i] - e[j] - t.to.frac_bits);
                            sat += u64::from(over);
                            self.mem.a[i][j] = raw;
                        }
                    }
                    sat
                }
            };
        self.arith.stats.saturations[Buf::A as usize] += sat;
    }

    /// Normalisation of the prediction, the input policy, h, C and z - h.
    fn prepare(&mut self, s: &Sample) -> Prepared {
        if let Err(e) = host::normalise_quaternion(&mut self.x) {
            return Prepared::Failed { e, imu: Source::Absent, camera: Source::Absent };
        }
        let (imu, imu_src) = match (s.imu, self.last_imu) {
            (Some(v), _) => (Some(v), Source::Fresh),
            (None, Some(prev)) => (Some(prev), Source::Reused),
            (None, None) => (None, Source::Absent),
        };
        if let Some(v) = s.imu {
            self.last_imu = Some(v);
        }
        if let Some(m) = s.markers {
            self.last_markers = Some(m);
            self.degraded = false;
        }
        let policy = if self.degraded { LossPolicy::ReuseLast } else { self.cfg.policy };
        let (markers, cam_src) = match (s.markers, policy) {
            (Some(m), _) => (Some(m), Source::Fresh),
            (None, LossPolicy::ReuseLast) => match self.last_markers {
                Some(m) => (Some(m), Source::Reused),
                None => (None, Source::Absent),
            },
            (None, LossPolicy::ImuOnly) => (None, Source::Absent),
        };
        let st = &mut self.stats;
        match imu_src {
            Source::Reused => st.imu_reused += 1,
            Source::Absent => st.imu_absent += 1,
            Source::Fresh => {}
        }
        match cam_src {
            Source::Reused => st.camera_reused += 1,
            Source::Absent => st.camera_absent += 1,
            Source::Fresh => {}
        }
        let Some(z) = imu else {
            return Prepared::NoImu { imu: imu_src, camera: cam_src };
        };
        let lin = host::linearise_into(&mut self.lin, &self.x, &self.cfg.host, self.cfg.variant, markers.as_ref())
            .and_then(|()| host::innovation(&self.lin, &z));
        match lin {
            Ok(nu) => {
                self.nu = nu;
                Prepared::Update { imu: imu_src, camera: cam_src }
            }
            Err(e) => Prepared::Failed { e, imu: imu_src, camera: cam_src },
        }
    }

    /// H~ = W C D on H's structure (the state-dependent entries; the constant ones are in
    /// place) and nu~ = W (z - h), over the step's rows.
    fn write_measurement(&mut self) {
        let rows = self.lin.rows;
        let tb = &self.tables;
        let (sat_h, sat_nu) = match (tb.hn, self.arith.rounding) {
            (Some((nh, nn)), Rounding::Nearest) => h_fast::<true>(&mut self.mem, tb, &nh, &nn, &self.lin, &self.nu),
            (Some((nh, nn)), Rounding::Truncate) => h_fast::<false>(&mut self.mem, tb, &nh, &nn, &self.lin, &self.nu),
            _ => {
                let e = &self.cfg.plan.state_exp;
                let tn = Target::new(self.arith.fmt(Buf::Nu), self.arith.rounding);
                let (mut sat_h, mut sat_nu) = ([0u64; 2], 0);
                for (r, row) in tb.h_rows.iter().enumerate().take(rows) {
                    let th = Target::new(self.arith.fmt(h_buf(r)), self.arith.rounding);
                    let w = self.weights[r];
                    // m_r C_rj: a 31-bit mantissa times an i32 word, exact in an i64.
                    let s = w.frac_bits + host::c_format(r).frac_bits - th.to.frac_bits;
                    let (c, h) = (&self.lin.c[r], &mut self.mem.h[r]);
                    for &j in row.cols() {
                        let j = usize::from(j);
                        let (raw, over) = th.convert(w.mantissa * i64::from(c[j]), s - e[j]);
                        sat_h[usize::from(r >= program::IMU_MEAS_ROWS)] += u64::from(over);
                        h[j] = raw;
                    }
                    let (raw, over) = tn.requantize(w.mantissa * i64::from(self.nu[r]), w.frac_bits + host::meas_format(r).frac_bits);
                    sat_nu += u64::from(over);
                    self.mem.nu[r] = raw;
                }
                (sat_h, sat_nu)
            }
        };
        self.arith.stats.saturations[Buf::H as usize] += sat_h[0] + tb.h_const_sat[0];
        self.arith.stats.saturations[Buf::HCam as usize] += sat_h[1] + tb.h_const_sat[1];
        self.arith.stats.saturations[Buf::Nu as usize] += sat_nu;
    }

    /// x <- x + D dx~ in place, each state rounded once to its host format ([`corrected`]);
    /// on an error x is as it was. [`Filter::uncorrect`] undoes it.
    ///
    /// [`corrected`]: Filter::corrected
    fn correct(&mut self) -> Result<(), HostError> {
        let Some(pow) = &self.tables.dx_pow else {
            let x = self.corrected()?;
            self.x_saved = self.x;
            self.x = x;
            return Ok(());
        };
        let mut failed = None;
        for (i, (xi, &dx)) in self.x.iter_mut().zip(&self.mem.dx).enumerate() {
            // No rounding: x_i + dx~_i 2^k_i exactly (|dx~_i| < 2^31, k_i <= 30), which must fit
            // x_i's i32 word: in i32 arithmetic, one multiply and one add whose overflows are
            // checked (dx~_i's range on its high word). Where the product alone overflows, the
            // general sum below (exact too) decides.
            let d = dx as i32;
            let sum = if (dx >> 32) as i32 == d >> 31 { d.checked_mul(pow[i]).and_then(|t| xi.checked_add(t)) } else { None };
            if let Some(v) = sum {
                *xi = v;
            } else {
                // Not a word of the plan's dx format, or out of range: the general sum.
                match corrected_word(&self.cfg, &self.arith, i, *xi, dx) {
                    Ok(v) => *xi = v,
                    Err(e) => {
                        failed = Some((i, e));
                        break;
                    }
                }
            }
        }
        match failed {
            None => Ok(()),
            Some((i, e)) => {
                self.uncorrect(i);
                Err(e)
            }
        }
    }

    /// Undoes [`Filter::correct`] on the states before `n` (exact on the fast path, which
    /// does not round: x_i - dx~_i 2^k_i; the general path restores its copy).
    fn uncorrect(&mut self, n: usize) {
        match &self.tables.dx_pow {
            Some(pow) => {
                for i in 0..n {
                    self.x[i] = i64::from(self.x[i]).wrapping_sub(self.mem.dx[i].wrapping_mul(pow[i].into())) as i32;
                }
            }
            None => self.x = self.x_saved,
        }
    }

    /// x + D dx~, each state rounded once to its host format.
    fn corrected(&self) -> Result<State, HostError> {
        let mut x = self.x;
        match &self.tables.dx_pow {
            // No rounding: x_i + dx~_i 2^k_i exactly (one multiply-accumulate: |dx~_i| < 2^31,
            // k_i <= 30), which must fit x_i's i32 word.
            Some(pow) => {
                for (i, (xi, (&dx, &k))) in x.iter_mut().zip(self.mem.dx.iter().zip(pow)).enumerate() {
                    *xi = match i32::try_from(dx) {
                        Ok(d) => i32::try_from(i64::from(*xi) + i64::from(d) * i64::from(k)).map_err(|_| HostError::Range("x + dx"))?,
                        // Not a word of the plan's dx format: the general sum.
                        Err(_) => corrected_word(&self.cfg, &self.arith, i, *xi, dx)?,
                    };
                }
            }
            None => {
                for (i, (xi, &dx)) in x.iter_mut().zip(&self.mem.dx).enumerate() {
                    *xi = corrected_word(&self.cfg, &self.arith, i, *xi, dx)?;
                }
            }
        }
        Ok(x)
    }

    /// P~_ii, raw words in the plan's P format.
    pub fn p_diag(&self) -> [i64; N_STATE] {
        core::array::from_fn(|i| self.mem.p[i][i])
    }

    /// P_ii = P~_ii 4^e_i (reports only).
    pub fn p_diag_value(&self, i: usize) -> f64 {
        let f = self.arith.fmt(Buf::P);
        let e = self.cfg.plan.state_exp[i];
        QFormat { word_bits: 64, frac_bits: f.frac_bits - 2 * e }.to_f64(self.mem.p[i][i])
    }

    /// Saturations of the conversions and the datapath (or the device), and accumulator
    /// overflows.
    pub fn saturations(&self) -> u64 {
        self.arith.stats.total_saturations() + self.arith.stats.acc_overflows + self.hot.device_saturations()
    }

    /// The comparison line of this state after a step (`None`: the initial state). P~'s
    /// diagonal is current after every step (the envelope check reads it).
    pub fn line(&self, k: i64, report: Option<&StepReport>) -> StateLine<'_, H> {
        StateLine { k, filter: self, report: report.copied() }
    }
}

/// x_i + 2^e_i dx~_i, rounded once to x_i's format.
fn corrected_word(cfg: &FilterConfig, arith: &FixedArith, i: usize, xi: i32, dx: i64) -> Result<i32, HostError> {
    let fx = host::state_format(i);
    let fdx = arith.fmt(Buf::Dx).frac_bits - cfg.plan.state_exp[i];
    let at = fx.frac_bits.max(fdx);
    let sum = shl_exact(i64::from(xi), at - fx.frac_bits)
        .zip(shl_exact(dx, at - fdx))
        .and_then(|(a, b)| a.checked_add(b))
        .ok_or(HostError::Range("x + dx"))?;
    match Target::new(fx, Rounding::Nearest).requantize(sum, at) {
        (raw, false) => Ok(raw as i32),
        (_, true) => Err(HostError::Range("x + dx")),
    }
}

/// `v * 2^k` (k >= 0) if it fits an `i64`.
fn shl_exact(v: i64, k: i32) -> Option<i64> {
    if v == 0 {
        return Some(0);
    }
    let k = u32::try_from(k).ok().filter(|&k| k < 63)?;
    let t = v << k;
    (t >> k == v).then_some(t)
}

impl Tables {
    fn new(cfg: &FilterConfig, weights: &[Weight; N_MEAS]) -> Tables {
        let (plan, e) = (&cfg.plan, &cfg.plan.state_exp);
        let rounding = plan.rounding;
        let (fa_plan, fnu) = (plan.format(Buf::A), plan.format(Buf::Nu));
        let fh = |r: usize| plan.format(h_buf(r));
        let mut fast = true;
        let mut shift = |from: i32, to: i32| match Narrow::shift(from, to) {
            Some(s) => s,
            None => {
                fast = false;
                0
            }
        };
        let fa = host::A.frac_bits;
        let mut a_shift = [[0; 7]; 4];
        for (i, row) in a_shift.iter_mut().enumerate() {
            for (j, sh) in row.iter_mut().enumerate().filter(|&(j, _)| j != i) {
                *sh = shift(fa + e[i] - e[j], fa_plan.frac_bits);
            }
        }
        let a = Narrow::new(fa_plan).filter(|_| fast);
        let ta = Target::new(fa_plan, rounding);
        let a_const_sat = A_STRUCTURE
            .iter()
            .enumerate()
            .flat_map(|(i, cols)| cols.iter().map(move |&j| (i, j)))
            .filter_map(|(i, j)| a_constant(cfg.host.ts, i, j).map(|v| ta.convert(v.into(), fa + e[i] - e[j] - fa_plan.frac_bits).1))
            .map(u64::from)
            .sum();

        let mut h_const_sat = [0; 2];
        let mut h_rows = [HRow::default(); N_MEAS];
        for (r, (row, cols)) in h_rows.iter_mut().zip(&H_STRUCTURE).enumerate() {
            let th = Target::new(fh(r), rounding);
            let w = weights[r];
            let s = w.frac_bits + host::c_format(r).frac_bits;
            for &j in cols.iter() {
                match host::c_constant(&cfg.host, cfg.variant, r, j) {
                    Some(c) => {
                        h_const_sat[usize::from(r >= program::IMU_MEAS_ROWS)] +=
                            u64::from(th.convert(w.mantissa * i64::from(c), s - e[j] - fh(r).frac_bits).1)
                    }
                    None => {
                        row.col[usize::from(row.len)] = j as u8;
                        row.len += 1;
                    }
                }
            }
        }
        // The fast path's shifts: every one in 2..=62, the rows' columns those it walks.
        let mut fast = true;
        let mut shift_row = |words: &mut dyn Iterator<Item = (usize, i32)>, to: i32| {
            let mut row = ShiftRow { hi: true, k: [0; N_STATE] };
            let mut shifts = [None; N_STATE];
            for (j, from) in words {
                shifts[j] = Narrow::shift(from, to);
                fast &= shifts[j].is_some();
                row.hi &= shifts[j].and_then(|s| Narrow::hi_shift(s, rounding)).is_some();
            }
            for (k, s) in row.k.iter_mut().zip(shifts) {
                *k = s.and_then(|s| if row.hi { Narrow::hi_shift(s, rounding) } else { Some(Narrow::mul_code(s, rounding)) }).unwrap_or(0);
            }
            row
        };
        let h_shift = core::array::from_fn(|r| {
            let s = weights[r].frac_bits + host::c_format(r).frac_bits;
            shift_row(&mut h_rows[r].cols().iter().map(|&j| (usize::from(j), s - e[usize::from(j)])), fh(r).frac_bits)
        });
        let nu_shift =
            core::array::from_fn(|r| shift_row(&mut core::iter::once((0, weights[r].frac_bits + host::meas_format(r).frac_bits)), fnu.frac_bits));
        let gyro_cols = h_rows[0].len > 0;
        let walked = |r: usize| match r {
            0..=2 if gyro_cols => &GYRO_COLS[..],
            0..=2 => &[][..],
            3..=5 => &ACC_COLS[..],
            _ => &CAM_COLS[..],
        };
        fast &= (0..N_MEAS).all(|r| h_rows[r].cols().iter().map(|&j| usize::from(j)).eq(walked(r).iter().copied()));
        // One narrow bound for both kinds of rows (the bound depends on the word length alone).
        fast &= fh(0).word_bits == fh(N_MEAS - 1).word_bits;
        let hn = Narrow::new(fh(0)).zip(Narrow::new(fnu)).filter(|_| fast);
        // Weights are below 2^31 (normalised to (2^29, 2^30], or 1 = 2^30 unwhitened).
        let m = core::array::from_fn(|r| weights[r].mantissa as i32);

        let fdx = plan.format(Buf::Dx);
        let dx_pow = (fdx.word_bits <= 30)
            .then(|| {
                let mut pow = [0; N_STATE];
                for (i, p) in pow.iter_mut().enumerate() {
                    let k = host::state_format(i).frac_bits - (fdx.frac_bits - e[i]);
                    *p = 1i32.checked_shl(u32::try_from(k).ok().filter(|&k| k <= 30)?)?;
                }
                Some(pow)
            })
            .flatten();
        Tables { a_shift, a, a_const_sat, h_rows, h_shift, nu_shift, hn, gyro_cols, h_const_sat, m, dx_pow }
    }
}

/// The state-dependent A~ words on the fast path; returns the saturations.
#[inline(always)]
fn a_fast<const NEAREST: bool>(mem: &mut [[i64; N_STATE]; N_STATE], n: &Narrow, shift: &[[u8; 7]; 4], a: &host::Transition) -> u64 {
    let mut sat = 0u32;
    for i in 0..4 {
        for j in 0..7 {
            if i != j {
                let (raw, over) = n.convert_i32::<NEAREST>(a.q_rows[i][j], shift[i][j].into());
                if over {
                    sat += 1;
                }
                mem[i][j] = raw;
            }
        }
    }
    sat.into()
}

/// The state-dependent H~ words and nu~ on the fast path; returns the saturations (of H~'s
/// IMU rows and camera rows, and of nu~).
#[inline(always)]
fn h_fast<const NEAREST: bool>(
    mem: &mut Memory<i64, Recip>,
    tb: &Tables,
    nh: &Narrow,
    nn: &Narrow,
    lin: &Linearisation,
    nu: &[i32; N_MEAS],
) -> ([u64; 2], u64) {
    let (mut sat_h, mut sat_cam, mut sat_nu) = (0u32, 0u32, 0u32);
    let rows = lin.rows.min(N_MEAS);
    // A loop per kind of row, its columns (GYRO_COLS, ACC_COLS, CAM_COLS) constants: unrolled,
    // each word at a constant offset, no dispatch per row.
    if tb.gyro_cols {
        for r in 0..rows.min(3) {
            h_words!(NEAREST, nh, tb.m[r], &lin.c[r], &mut mem.h[r], &tb.h_shift[r], sat_h, [4, 5, 6]);
        }
    }
    for r in 3..rows.min(6) {
        h_words!(NEAREST, nh, tb.m[r], &lin.c[r], &mut mem.h[r], &tb.h_shift[r], sat_h, [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 16, 17, 18]);
    }
    for r in 6..rows {
        h_words!(NEAREST, nh, tb.m[r], &lin.c[r], &mut mem.h[r], &tb.h_shift[r], sat_cam, [0, 1, 2, 3, 10, 11, 12]);
    }
    for r in 0..rows {
        let (m, sn) = (tb.m[r], &tb.nu_shift[r]);
        let (raw, over) = if sn.hi { nn.mul_hi::<NEAREST>(m, nu[r], sn.k[0].into()) } else { nn.mul::<NEAREST>(m, nu[r], sn.k[0]) };
        sat_nu += u32::from(over);
        mem.nu[r] = raw;
    }
    ([sat_h.into(), sat_cam.into()], sat_nu.into())
}

/// The words of one row of H~ on the fast path at the constant columns given (a row's
/// [`ShiftRow`]: all by [`Narrow::mul_hi`] if `hi`, else each by its code), counting
/// saturations into `$sat`.
macro_rules! h_words {
    ($nearest:ident, $n:expr, $m:expr, $c:expr, $h:expr, $sh:expr, $sat:ident, [$($j:literal),*]) => {{
        let (n, m, c, h, sh) = ($n, $m, $c, $h, $sh);
        if sh.hi {
            $(
                let (raw, over) = n.mul_hi::<$nearest>(m, c[$j], sh.k[$j].into());
                // (A branch, not an add of the flag: the hot path then keeps no flag at all.)
                if over {
                    $sat += 1;
                }
                h[$j] = raw;
            )*
        } else {
            $(
                let (raw, over) = n.mul::<$nearest>(m, c[$j], sh.k[$j]);
                if over {
                    $sat += 1;
                }
                h[$j] = raw;
            )*
        }
    }};
}
use h_words;

/// How the host share's part before the update ended (h, C and z - h are in the filter's
/// `lin` and `nu`).
enum Prepared {
    Update { imu: Source, camera: Source },
    NoImu { imu: Source, camera: Source },
    Failed { e: HostError, imu: Source, camera: Source },
}

/// W = Qz^-1/2 from Qz in [`host::VARIANCE`], in integer arithmetic (module doc).
pub fn whitening_weight(qz: i64) -> Option<Weight> {
    const S: QFormat = host::VARIANCE; // sqrt(Qz) <= sqrt(2) fits Q2.62 too
    let s = sqrt_floor(qz, host::VARIANCE, S).ok().filter(|&s| s > 0)?;
    let b = 64 - s.leading_zeros() as i32;
    // s in [2^(b-1), 2^b) ulps: 1/s in (2^(62-b), 2^(63-b)], mantissa in (2^29, 2^30].
    let frac_bits = 29 + b - S.frac_bits;
    let out = QFormat::new(32, frac_bits).ok()?;
    let mantissa = recip_floor(s, S, out).ok()?;
    Some(Weight { mantissa, frac_bits })
}

/// The header of the comparison lines ([`StateLine`]).
pub const STATE_LINE_HEADER: &str =
    "state,k,outcome,rows,imu,camera,x0..x24 (raw words, host::state_format),P~00..P~24,24 (raw words, the plan's P format)";

/// One comparison line: `state,k,outcome,rows,imu,camera,x0,..,x24,P~00,..,P~24,24`, all
/// integers (raw words) but the outcome (`init`, `ok`, `noimu`, `chol<pivot>`, `host`, `dev`) and the
/// sources (`f` fresh, `r` reused, `-` absent). The firmware prints these and the host
/// computes them with the same code; `sim/qemu/run-firmware.sh` compares them.
#[derive(Debug, Clone, Copy)]
pub struct StateLine<'a, H: HotSpots = Software> {
    pub k: i64,
    pub filter: &'a Filter<H>,
    pub report: Option<StepReport>,
}

impl<H: HotSpots> fmt::Display for StateLine<'_, H> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "state,{}", self.k)?;
        match self.report {
            None => f.write_str(",init,0,-,-")?,
            Some(r) => {
                match r.outcome {
                    Outcome::Updated => f.write_str(",ok")?,
                    Outcome::NoImu => f.write_str(",noimu")?,
                    Outcome::CholeskyFailed { pivot } => write!(f, ",chol{pivot}")?,
                    Outcome::Host(_) => f.write_str(",host")?,
                    Outcome::Device(_) => f.write_str(",dev")?,
                }
                write!(f, ",{},{},{}", r.rows, r.imu.tag(), r.camera.tag())?;
            }
        }
        for v in &self.filter.x {
            write!(f, ",{v}")?;
        }
        for v in self.filter.p_diag() {
            write!(f, ",{v}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    //! The conversions of a step (the fast paths of [`Tables`], constant words written once)
    //! against the full rewrite they replace, word for word, at random plans and values.
    use super::*;
    use crate::host::{HostConfig, SetupF64};

    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn below(&mut self, n: u64) -> u64 {
            self.next() % n
        }
        fn range(&mut self, lo: i32, hi: i32) -> i32 {
            lo + self.below((hi - lo + 1) as u64) as i32
        }
        /// An i32 of any magnitude, sometimes an edge.
        fn word(&mut self) -> i32 {
            match self.below(20) {
                0 => i32::MIN,
                1 => i32::MAX,
                2 => 0,
                _ => (self.next() as i32) >> self.below(32),
            }
        }
    }

    fn host_config() -> HostConfig {
        HostConfig::from_f64(&SetupF64 {
            ts: 0.01,
            gravity: [0.0, 0.0, 9.81],
            r_imu: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            o_imu: [0.698, 0.499, 0.556],
            k_int: [[812.5, 0.0, 322.4], [0.0, 816.0, 239.4], [0.0, 0.0, 1.0]],
            r_cam: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
            markers: [[0.801, 0.4995, 0.0], [0.701, 0.3995, 0.0], [0.601, 0.4995, 0.0], [0.701, 0.5995, 0.1]],
            qx_diag: core::array::from_fn(|i| if i < 19 { 1e-5 } else { 0.0 }),
            qz_diag: [1.7e-5, 1.6e-5, 1.8e-5, 5.2e-5, 3.5e-5, 1.7e-4, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3],
        })
        .unwrap()
    }

    /// A plan: near the shipped one (fast paths) or anywhere (mostly the general path).
    fn plan(rng: &mut Rng) -> PlanWords {
        let shipped = [19, 18, 16, 23, 9, 15, 20, 12, 7, 16, 24, 8, 19, 12, 18, 11, 24, 17, 14, 16];
        let shipped_exp = [-4, -9, -10, -8, -8, -8, -8, -7, -7, -7, -11, -11, -10, -7, -7, -7, -7, -7, -7, 0, 0, 0, 0, 0, 0];
        let near = rng.below(3) != 0;
        let word_bits = if near { rng.range(8, 31) as u32 } else { [8, 18, 26, 30, 31, 32, 48, 64][rng.below(8) as usize] };
        let formats = core::array::from_fn(|b| {
            let f = if near { shipped[b] + rng.range(-12, 12) } else { rng.range(-64, 126) };
            QFormat::new(word_bits, f).unwrap()
        });
        let state_exp = core::array::from_fn(|i| if near { shipped_exp[i] + rng.range(-3, 3) } else { rng.range(-40, 40) });
        let rounding = if rng.below(2) == 0 { Rounding::Nearest } else { Rounding::Truncate };
        let meas_exp =
            core::array::from_fn(|r| if near { [-6, -6, -6, -4, -3, -7, 0, 0, 0, 0, 0, 0, 0, 0][r] + rng.range(-2, 2) } else { rng.range(-12, 12) });
        let p_clamp = PlanWords::unit_p_clamp(formats[Buf::P as usize]);
        PlanWords { word_bits, rounding, formats, state_exp, meas_exp, whiten: rng.below(4) != 0, state_bump: [0; N_STATE], p_clamp }
    }

    /// What the conversions wrote before [`Tables`]: every word on the structure, each with
    /// `requantize_i64` (the A~, H~ and nu~ words and their saturation counts).
    fn full_rewrite<H: HotSpots>(f: &Filter<H>, a: &host::Transition) -> (Memory<i64, Recip>, [u64; Buf::COUNT]) {
        let (mut mem, mut sat) = (f.mem.clone(), [0; Buf::COUNT]);
        let e = &f.cfg.plan.state_exp;
        let mut put = |b: Buf, v: i64, from: i32| {
            let (raw, over) = requantize_i64(v, from, f.arith.fmt(b), f.arith.rounding, Overflow::Saturate);
            sat[b as usize] += u64::from(over);
            raw
        };
        for (i, cols) in A_STRUCTURE.iter().enumerate() {
            for &j in cols.iter() {
                mem.a[i][j] = put(Buf::A, a.get(i, j).into(), host::A.frac_bits + e[i] - e[j]);
            }
        }
        for (r, cols) in H_STRUCTURE.iter().enumerate().take(f.lin.rows) {
            let w = f.weights[r];
            for &j in cols.iter() {
                mem.h[r][j] = put(h_buf(r), w.mantissa * i64::from(f.lin.c[r][j]), w.frac_bits + host::c_format(r).frac_bits - e[j]);
            }
            mem.nu[r] = put(Buf::Nu, w.mantissa * i64::from(f.nu[r]), w.frac_bits + host::meas_format(r).frac_bits);
        }
        (mem, sat)
    }

    /// x + D dx~ as before [`Tables`] (`corrected_word` for every state).
    fn corrected_reference<H: HotSpots>(f: &Filter<H>) -> Result<State, HostError> {
        let mut x = f.x;
        for (i, xi) in x.iter_mut().enumerate() {
            *xi = corrected_word(&f.cfg, &f.arith, i, *xi, f.mem.dx[i])?;
        }
        Ok(x)
    }

    #[test]
    fn conversions_are_the_full_rewrite() {
        let mut rng = Rng(0x2545_f491_4f6c_dd1d);
        let cfg_host = host_config();
        let (mut fast, mut general, mut steps, mut rows_hi, mut hi_rows, mut corrections) = (0, 0, 0, [0; 2], [0; 2], [0; 2]);
        for _ in 0..600 {
            let variant = if rng.below(2) == 0 { Variant::Published } else { Variant::Corrected };
            let cfg = FilterConfig {
                host: cfg_host,
                plan: plan(&mut rng),
                variant,
                form: UpdateForm::Symmetric,
                policy: LossPolicy::ReuseLast,
                gate: None,
            };
            let Ok(mut f) = Filter::new(cfg, [0; N_STATE]) else { continue };
            let tb = &f.tables;
            fast += usize::from(tb.a.is_some()) + usize::from(tb.hn.is_some()) + usize::from(tb.dx_pow.is_some());
            general += usize::from(tb.a.is_none()) + usize::from(tb.hn.is_none()) + usize::from(tb.dx_pow.is_none());
            if tb.hn.is_some() {
                // Words by the path they take: the low words' or the high word's.
                for (r, row) in tb.h_shift.iter().enumerate() {
                    for &j in tb.h_rows[r].cols() {
                        rows_hi[usize::from(row.hi || row.k[usize::from(j)] & Narrow::HI != 0)] += 1;
                    }
                }
                for row in &tb.nu_shift {
                    rows_hi[usize::from(row.hi || row.k[0] & Narrow::HI != 0)] += 1;
                }
                for row in tb.h_shift.iter().zip(&tb.h_rows).filter(|(_, c)| c.len > 0).map(|(row, _)| row) {
                    hi_rows[usize::from(row.hi)] += 1;
                }
            }
            for _ in 0..20 {
                steps += 1;
                let q_rows = core::array::from_fn(|i| core::array::from_fn(|j| if i == j { 1 << host::A.frac_bits } else { rng.word() }));
                let a = host::Transition { ts: cfg_host.ts, q_rows };
                f.lin.rows = if rng.below(3) == 0 { IMU_ROWS } else { N_MEAS };
                for (r, cols) in H_STRUCTURE.iter().enumerate() {
                    for &j in cols.iter() {
                        f.lin.c[r][j] = host::c_constant(&cfg_host, variant, r, j).unwrap_or_else(|| rng.word());
                    }
                }
                f.nu = core::array::from_fn(|_| rng.word());
                let (want, want_sat) = full_rewrite(&f, &a);
                let before = f.arith.stats.saturations;
                f.trans = a;
                f.write_transition();
                f.write_measurement();
                assert_eq!(f.mem.a, want.a, "A~, plan {:?}", cfg.plan);
                assert_eq!(f.mem.h, want.h, "H~, plan {:?}", cfg.plan);
                assert_eq!(f.mem.nu, want.nu, "nu~, plan {:?}", cfg.plan);
                for b in [Buf::A, Buf::H, Buf::HCam, Buf::Nu] {
                    assert_eq!(
                        f.arith.stats.saturations[b as usize] - before[b as usize],
                        want_sat[b as usize],
                        "{b:?} saturations, plan {:?}",
                        cfg.plan
                    );
                }
                let wd = cfg.plan.format(Buf::Dx).word_bits;
                // Mostly small corrections of states with headroom (they succeed), sometimes
                // any words (most overflow).
                let small = rng.below(4) != 0;
                f.x = core::array::from_fn(|_| if small { rng.word() >> 2 } else { rng.word() });
                f.mem.dx = core::array::from_fn(|_| match rng.below(if small { 40 } else { 8 }) {
                    0 => rng.word().into(),
                    1 => (rng.next() as i64) >> rng.below(64),
                    _ if small => i64::from(rng.word()) >> (32 - wd.min(32) + rng.below(u64::from(wd.min(32))) as u32),
                    _ => i64::from(rng.word()) >> (32 - wd.min(32)),
                });
                let (x, want) = (f.x, corrected_reference(&f));
                assert_eq!(f.corrected(), want, "x + D dx~, plan {:?}", cfg.plan);
                // In place: the same words, or x unchanged on an error; uncorrect undoes it.
                match (f.correct(), want) {
                    (Ok(()), Ok(w)) => {
                        assert_eq!(f.x, w, "in place, plan {:?}", cfg.plan);
                        f.uncorrect(N_STATE);
                        assert_eq!(f.x, x, "undone, plan {:?}", cfg.plan);
                        corrections[0] += 1;
                    }
                    (Err(e), Err(w)) => {
                        assert_eq!((e, f.x), (w, x), "plan {:?}", cfg.plan);
                        corrections[1] += 1;
                    }
                    (got, want) => panic!("{got:?} but {want:?}, plan {:?}", cfg.plan),
                }
            }
        }
        assert!(steps > 5_000 && fast > 300 && general > 300, "steps {steps}, fast {fast}, general {general}");
        assert!(rows_hi[0] > 1000 && rows_hi[1] > 1000, "fast words with a shift below 32 and above: {rows_hi:?}");
        assert!(hi_rows[0] > 500 && hi_rows[1] > 500, "rows of H~ with a word on the low words and all on the high word: {hi_rows:?}");
        assert!(corrections[0] > 500 && corrections[1] > 500, "corrections that succeed and that fail: {corrections:?}");
    }

    /// The state-dependent words of A~ are in its first `A_STATE_ROWS` rows, and the
    /// conversion writes only those (`write_transition`: the other words stay as constructed).
    #[test]
    fn only_the_quaternion_rows_of_a_depend_on_the_state() {
        let cfg_host = host_config();
        for (i, cols) in A_STRUCTURE.iter().enumerate() {
            for &j in cols.iter() {
                assert_eq!(a_constant(cfg_host.ts, i, j).is_none(), i < A_STATE_ROWS && j != i, "A[{i}][{j}]");
            }
        }
        let mut rng = Rng(0x5851_f42d_4c95_7f2d);
        for _ in 0..50 {
            let cfg = FilterConfig {
                host: cfg_host,
                plan: plan(&mut rng),
                variant: Variant::Published,
                form: UpdateForm::Symmetric,
                policy: LossPolicy::ReuseLast,
                gate: None,
            };
            let Ok(mut f) = Filter::new(cfg, [0; N_STATE]) else { continue };
            let before = f.mem.a;
            f.trans.q_rows = core::array::from_fn(|i| core::array::from_fn(|j| if i == j { 1 << host::A.frac_bits } else { rng.word() }));
            f.write_transition();
            for (i, (a, b)) in f.mem.a.iter().zip(&before).enumerate().skip(A_STATE_ROWS) {
                assert_eq!(a, b, "row {i} of A~ changed");
            }
        }
    }

    /// The words `c_constant` names are the ones `linearise` writes, at any state.
    #[test]
    fn constant_c_entries_are_linearise_s() {
        let cfg = host_config();
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let px = [[320 << 20, 240 << 20], [300 << 20, 200 << 20], [350 << 20, 260 << 20], [310 << 20, 250 << 20]];
        let mut constants = 0;
        for _ in 0..200 {
            let mut x: State = core::array::from_fn(|_| (rng.next() as i32) >> 6);
            x[0] = (1 << 29) + ((rng.next() as u32) >> 4) as i32; // q_0 in [0.5, 0.75)
            host::normalise_quaternion(&mut x).unwrap();
            for variant in [Variant::Published, Variant::Corrected] {
                let lin = host::linearise(&x, &cfg, variant, Some(&px)).unwrap();
                for (r, cols) in H_STRUCTURE.iter().enumerate() {
                    for &j in cols.iter() {
                        if let Some(c) = host::c_constant(&cfg, variant, r, j) {
                            assert_eq!(lin.c[r][j], c, "C[{r}][{j}] {variant:?}");
                            constants += 1;
                        }
                    }
                }
            }
        }
        assert_eq!(constants, 200 * (6 + 6 + 9));
    }
}
