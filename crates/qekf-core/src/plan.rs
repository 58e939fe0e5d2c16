//! What the coprocessor and its driver need of a scaling plan (`no_std`): every buffer's
//! number format, the rounding, the state scaling D = diag(2^e) and whether measurement rows
//! are whitened.
//!
//! The plan itself is derived on the host (`qekf::qmodel::plan`: a calibration run in f64 gives
//! the state exponents and every buffer's range); `ScalingPlan::words()` converts it to this
//! value and `qekf plan --emit-rust F` writes it as Rust source (`firmware/src/plan_generated.rs`,
//! kept up to date by `tests/firmware_filter.rs`).
//!
//! The whitening weights W = R^-1/2 are not part of the plan: they follow from the setup's
//! Qz, which the host share holds (`host::HostConfig::qz_diag`); [`crate::filter`] derives them
//! in integer arithmetic at start-up. The plan's measurement exponents (`meas_exp`) scale each
//! whitened row by one more power of two (R~ = diag(4^-meas_exp)).

use core::fmt;

use crate::datapath::FixedArith;
use crate::program::{Buf, N_MEAS, N_STATE};
use crate::qformat::{QFormat, Rounding, MAX_FRAC_BITS, MAX_WORD_BITS, MIN_FRAC_BITS, MIN_WORD_BITS};

/// Largest |state exponent| a plan may have (D = diag(2^e)): the filter's format conversions
/// shift by state exponents, and this keeps every shift well inside `i64`.
pub const MAX_STATE_EXP: i32 = 40;

/// Largest extra state exponent ([`PlanWords::state_bump`]) a plan may have.
pub const MAX_STATE_BUMP: i32 = 4;

/// A scaling plan as words: the buffer formats, the rounding, the state scaling, whitening.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PlanWords {
    /// The word length of every buffer.
    pub word_bits: u32,
    /// Rounding of every write-back (and of the driver's conversions into the buffers).
    pub rounding: Rounding,
    /// Indexed by `Buf as usize`.
    pub formats: [QFormat; Buf::COUNT],
    /// D = diag(2^state_exp): x~ = D^-1 x, P~ = D^-1 P D^-1.
    pub state_exp: [i32; N_STATE],
    /// Measurement row r is scaled by `2^-meas_exp[r]` after the whitening (the weight of row r
    /// is `2^-meas_exp[r]` R_rr^-1/2, R~_rr = `4^-meas_exp[r]`): the calibration scales the IMU's
    /// rows up until their S~_rr reach the camera's, so that S's one binary point serves both
    /// (`qekf::qmodel::plan`).
    pub meas_exp: [i32; N_MEAS],
    /// Measurement rows are whitened by R^-1/2; otherwise they pass unscaled (but for
    /// `meas_exp`).
    pub whiten: bool,
    /// The extra state exponents (part of `state_exp`, 0..=[`MAX_STATE_BUMP`]): the envelope
    /// holds P~_ii <= `4^-state_bump[i]` ([`PlanWords::p_limit_word`]); a step that ends above
    /// it has left the envelope.
    pub state_bump: [i32; N_STATE],
    /// Past the envelope, P~_ii is clamped to this word (P's format): the largest P~_ii of the
    /// calibration, at most the limit.
    pub p_clamp: [i64; N_STATE],
}

/// Why a [`PlanWords`] cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PlanError {
    /// A buffer's format is outside the qformat Q1 ranges or not `word_bits` wide.
    Format(Buf),
    /// `word_bits` outside the Q1 range.
    WordBits(u32),
    /// A state exponent beyond +-[`MAX_STATE_EXP`].
    StateExp(usize),
    /// A measurement exponent beyond +-[`MAX_STATE_EXP`].
    MeasExp(usize),
    /// An extra state exponent outside 0..=[`MAX_STATE_BUMP`], or finer than P's resolution.
    StateBump(usize),
    /// A clamp word negative or above its limit.
    PClamp(usize),
}

impl fmt::Display for PlanError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            PlanError::Format(b) => write!(f, "buffer {}: format outside the qformat ranges or not the plan's word length", b.name()),
            PlanError::WordBits(w) => write!(f, "word length {w} outside {MIN_WORD_BITS}..={MAX_WORD_BITS}"),
            PlanError::StateExp(i) => write!(f, "state exponent {i} beyond +-{MAX_STATE_EXP}"),
            PlanError::MeasExp(r) => write!(f, "measurement exponent {r} beyond +-{MAX_STATE_EXP}"),
            PlanError::StateBump(i) => write!(f, "extra state exponent {i} outside 0..={MAX_STATE_BUMP} or finer than P's resolution"),
            PlanError::PClamp(i) => write!(f, "P's clamp word {i} negative or above its limit"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for PlanError {}

impl PlanWords {
    /// The format of buffer `b`.
    pub fn format(&self, b: Buf) -> QFormat {
        self.formats[b as usize]
    }

    /// Checks what the datapath and the filter assume: every format valid (Q1) and
    /// `word_bits` wide, the state and measurement exponents within +-[`MAX_STATE_EXP`].
    pub fn check(&self) -> Result<(), PlanError> {
        if !(MIN_WORD_BITS..=MAX_WORD_BITS).contains(&self.word_bits) {
            return Err(PlanError::WordBits(self.word_bits));
        }
        for b in Buf::ALL {
            let f = self.format(b);
            if f.word_bits != self.word_bits || !(MIN_FRAC_BITS..=MAX_FRAC_BITS).contains(&f.frac_bits) {
                return Err(PlanError::Format(b));
            }
        }
        if let Some(i) = self.state_exp.iter().position(|e| e.abs() > MAX_STATE_EXP) {
            return Err(PlanError::StateExp(i));
        }
        if let Some(r) = self.meas_exp.iter().position(|e| e.abs() > MAX_STATE_EXP) {
            return Err(PlanError::MeasExp(r));
        }
        let p_frac = self.format(Buf::P).frac_bits;
        if let Some(i) = self.state_bump.iter().position(|&b| !(0..=MAX_STATE_BUMP).contains(&b) || 2 * b > p_frac) {
            return Err(PlanError::StateBump(i));
        }
        match (0..N_STATE).find(|&i| !(0..=self.p_limit_word(i)).contains(&self.p_clamp[i])) {
            Some(i) => Err(PlanError::PClamp(i)),
            None => Ok(()),
        }
    }

    /// The clamp of a plan without a calibration (`Scaling::identity`'s): P~_ii <- 1, the
    /// word of 1 in P's format `p` (saturated if 1 is past its range).
    pub fn unit_p_clamp(p: QFormat) -> [i64; N_STATE] {
        let max = (1i64 << (p.word_bits - 1)) - 1;
        let one = if (0..63).contains(&p.frac_bits) { 1i64 << p.frac_bits } else { max };
        [one.min(max); N_STATE]
    }

    /// The envelope's limit on P~_ii as a word of P's format: `4^-state_bump[i]`, exactly (a
    /// checked plan has 2 `state_bump[i]` <= P's fractional bits). A step that ends with
    /// P~_ii above it has left the envelope (the host model's `Scaling::p_limit`).
    pub fn p_limit_word(&self, i: usize) -> i64 {
        let shift = self.format(Buf::P).frac_bits - 2 * self.state_bump[i];
        if (0..63).contains(&shift) {
            1i64 << shift
        } else {
            0
        }
    }

    /// The bit-exact datapath with this plan's formats and rounding.
    pub fn arith(&self) -> FixedArith {
        FixedArith::new(self.formats, self.rounding)
    }
}
