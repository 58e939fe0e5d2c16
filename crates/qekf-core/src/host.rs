//! The host share of an EKF step in fixed point, for the Cortex-M3 (no FPU): the state
//! transition f and the non-zeros of its Jacobian A, quaternion normalisation, h and the
//! non-zeros of C (both gyro-row variants), and the innovation z - h. It computes what the f64
//! reference (`qekf::ekf::model`) computes, in `i32` words, with `i64` exact sums and one
//! rounding per stored word through [`crate::qformat`]; the per-step functions use no `f64`
//! and no allocation. Only [`HostConfig::from_f64`] (run once at start-up) uses `f64`.
//!
//! # Arithmetic
//!
//! Every stored word is one [`Sum`]: exact products of two `i32` words (qformat Q2) added
//! exactly in an `i64` (Q3 with width 64), rounded once by `qformat::requantize` (Q4, `Nearest`,
//! so `|error| <= ulp / 2`, Q9). Nothing wraps or saturates silently: an `i64` overflow, a
//! result outside its format, or a quaternion norm outside `[0.5, 2)` is a
//! [`HostError::Range`] naming the quantity, and the caller keeps its previous state.
//!
//! # Formats
//!
//! All words are `i32`; `Qi.f` has i integer bits (sign included) and f = 32 - i fraction bits.
//! Ranges cover the Stewart platform with margin (the vendored trace uses: |q_i| <= 1,
//! |omega|, |alpha| < 0.03, |p| < 0.8 m, |a| < 0.08, |h_acc| < 10, camera |h| < 5, |C| < 1e3).
//!
//! | quantity | format | range | ulp |
//! | --- | --- | --- | --- |
//! | q; R(q), R_imu, R_imu R(q)^T; C gyro rows ([`QUAT`]) | Q2.30 | +-2 | 9.3e-10 |
//! | omega, alpha, b_g; h, z, z - h gyro rows ([`RATE`]) | Q4.28 | +-8 rad/s (/s) | 3.7e-9 |
//! | p, v, o_imu, markers, d = xi - p, R(q)^T d, omega x o_imu ([`METRE`]) | Q4.28 | +-8 m (/s) | 3.7e-9 |
//! | a, b_a, gravity; h, z, z - h accelerometer rows ([`ACCEL`]) | Q6.26 | +-32 m/s^2 | 1.5e-8 |
//! | A = I + Ts Ac and Ts ([`A`]) | Q3.29 | +-4 (Ts < 4 s) | 1.9e-9 |
//! | u_acc = a + g + Hc o_imu ([`U_ACC`]) | Q7.25 | +-64 m/s^2 | 3.0e-8 |
//! | W(omega, o_imu) ([`W_OMEGA`]) | Q7.25 | +-64 | 3.0e-8 |
//! | J(q, u_acc); C accelerometer rows ([`J_ACC`], [`C_ACC`]) | Q9.23 | +-256 | 1.2e-7 |
//! | K_int R_cam; marker pixels u, v ([`KR`], [`PIXEL`]) | Q12.20 | +-2048 (px) | 9.5e-7 |
//! | B = (S(m) K_int R_cam)[0..2] ([`B`]) | Q13.19 | +-4096 | 1.9e-6 |
//! | J(q, d) ([`J_CAM`]) | Q6.26 | +-32 | 1.5e-8 |
//! | h, z - h camera rows ([`H_CAM`]) | Q14.18 | +-8192 | 3.8e-6 |
//! | C camera rows ([`C_CAM`]) | Q17.15 | +-65536 | 3.1e-5 |
//! | diag Qx, diag Qz ([`VARIANCE`], `i64`, not used per step) | Q2.62 | +-2 | 2.2e-19 |
//!
//! The random states of `tests/host_share.rs` (any unit q, |omega_i|, |alpha_i| <= 1,
//! p in [0.2, 1.2] x [0, 1] x [0, 1] m, |v_i| <= 0.5, |a_i| <= 3, markers anywhere on a 640 x 480
//! image) never leave these formats.
//!
//! Camera rows are ~1e3 per metre here (B ~ focal length, |d| ~ 1 m), not 1e5: the principal
//! point cancels in the first two rows of S(m) K_int. [`state_format`], [`meas_format`] and
//! [`c_format`] give the format of every state, measurement and C row.
//!
//! # Error bounds (against the same function in real arithmetic, at the same inputs)
//!
//! Write e(y) for the error of a stored y, h(F) = ulp(F) / 2, and |.|_1 for sums of |entries|.
//! A product of stored words x~ y~ is off by at most |x| e(y) + |y| e(x) + e(x) e(y). Then:
//! * A: every entry of rows 0..4 is one rounding of Ts v / 2 (v = q_k or omega_k): h(A); 1 and
//!   Ts are exact. f: q' = A[0..4, 0..4] q (f is linear in q): |q|_1-minus-|q_i| times h(A), plus
//!   h(QUAT); omega, p, v rows (x_i + Ts x_{i+3}, exact sum): h(format); other rows exact.
//! * normalisation: n = floor sqrt |q|^2 (Q7), r = floor 1/n (Q8), q_k <- round(q_k r):
//!   |error| <= |q_k| d_r + h(QUAT), d_r = ulp max(1, 1 / (|q| (|q| - ulp))), ulp = ulp(QUAT).
//! * R(q): h(QUAT) per entry; R_imu R(q)^T row i: e_i = (|R_imu row i|_1 + 1) h(QUAT).
//! * h gyro: h(RATE). C gyro, omega columns: e_i (published) or 0 (corrected); b_g columns exact.
//! * omega x o: h(METRE). u_acc: e_u = |omega|_1 h(METRE) + h(U_ACC).
//! * h acc: sum_j (|u_j| e_i + |(R_imu R^T)_ij| e_u + e_i e_u) + h(ACCEL).
//! * J(q, u~): 4 |q|_1 e_u + h(J_ACC) (J is linear in u; each entry of J(q, du) is a sum of
//!   terms c q_a du_b with, net, sum_b |c| <= 4 for every q_a).
//!   C acc, q columns: |R_imu row i|_1 e_J + h(C_ACC); omega columns (R_imu R^T W~):
//!   sum_k (|(R_imu R^T)_ik| h(W_OMEGA) + |W_kj| e_i + e_i h(W_OMEGA)) + h(C_ACC); alpha columns
//!   (o x (R_imu R^T row i)): (|o|_1 - |o_j|) e_i + h(C_ACC); a columns: e_i + h(C_ACC).
//! * camera, per marker: d exact; B: h(B); R^T d: |d|_1 h(QUAT) + h(METRE); J(q, d): h(J_CAM);
//!   h: sum_j (|B_rj| e(R^T d)_j + |(R^T d)_j| h(B) + h(B) e(R^T d)_j) + h(H_CAM);
//!   C q columns: sum_k (|B_rk| h(J_CAM) + |J_kj| h(B) + h(B) h(J_CAM)) + h(C_CAM);
//!   C p columns: sum_k (|B_rk| h(QUAT) + |R_jk| h(B) + h(B) h(QUAT)) + h(C_CAM).
//! * z - h: exact subtraction, so the error of h.
//!
//! On the vendored setup and trace these are a few ulps of the output format (`tests/host_share.rs`
//! checks them at every replay state and at random states).
//!
//! # Cost per step (14 rows)
//!
//! Counted from the code: ~690 32x32->64 multiplies and ~290 roundings, plus 2 integer square
//! roots and 2 reciprocals (two normalisations per step). By function (multiplies /
//! roundings): [`predict`] 32 / 20; [`normalise_quaternion`] 8 / 4 plus one square root and one
//! reciprocal; [`linearise`] IMU rows 234 / 90, each marker 102 / 40; [`innovation`] 14 exact
//! subtractions.
//!
//! [`predict`], [`normalise_quaternion`] and [`linearise`] take the fast path of
//! [`crate::lean`] whenever its bounds hold (every state the filter meets on the vendored
//! trace): constant shifts, wrapping `i64` sums proven exact, the same words; otherwise they run
//! the exact code ([`predict_exact`], [`normalise_quaternion_exact`], [`linearise_exact`]:
//! [`Sum`], roundings through `qformat::requantize_i64`, `sqrt_floor` and `recip_floor` on
//! `u128`), which also names the errors. On the Cortex-M3 (QEMU, W = 26, 14 rows) the host
//! share of a step fell from ~36.6k to ~14.8k instructions with the fast path, and to ~8.6k
//! with the filter's in-place buffers ([`linearise_into`], [`predict_into`]: no zeroing or
//! by-value copies of the 1.4 kB [`Linearisation`] and of f(x) and A), one compare per
//! rounding for range and bound, and the normalisation's square root and reciprocal without
//! 64-bit divisions near unit norm: `linearise` ~6.6k, `predict` ~0.66k, each normalisation
//! ~0.15k, the sample's conversion into words ~0.4k (per part, from a run of the firmware
//! with its hot spots stubbed out).

use core::fmt;

use crate::program::{N_MEAS, N_STATE};
use crate::qformat::{recip_floor, requantize_i64, sqrt_floor, Overflow, QFormat, Rounding};

/// An `i32` format with `int_bits` integer bits, sign included.
const fn q32(int_bits: i32) -> QFormat {
    QFormat { word_bits: 32, frac_bits: 32 - int_bits }
}

/// Quaternion, rotation matrices, C gyro rows: Q2.30.
pub const QUAT: QFormat = q32(2);
/// Angular rate and acceleration (omega, alpha, b_g), gyro measurement rows: Q4.28.
pub const RATE: QFormat = q32(4);
/// Positions and velocities (p, v, o_imu, markers, d, R^T d, omega x o_imu): Q4.28.
pub const METRE: QFormat = q32(4);
/// Accelerations (a, b_a, gravity), accelerometer measurement rows: Q6.26.
pub const ACCEL: QFormat = q32(6);
/// A = I + Ts Ac, and Ts itself: Q3.29.
pub const A: QFormat = q32(3);
/// u_acc = a + g + Hc o_imu: Q7.25.
pub const U_ACC: QFormat = q32(7);
/// W(omega, o_imu): Q7.25.
pub const W_OMEGA: QFormat = q32(7);
/// J(q, u_acc): Q9.23.
pub const J_ACC: QFormat = q32(9);
/// C accelerometer rows: Q9.23.
pub const C_ACC: QFormat = q32(9);
/// C gyro rows (R_imu R(q)^T or R_imu, and I): Q2.30, the format of the rotation matrices.
pub const C_GYRO: QFormat = QUAT;
/// K_int R_cam: Q12.20.
pub const KR: QFormat = q32(12);
/// Marker pixel coordinates u, v: Q12.20.
pub const PIXEL: QFormat = q32(12);
/// B = first two rows of S([u, v, 1]) K_int R_cam: Q13.19.
pub const B: QFormat = q32(13);
/// J(q, d), d = xi - p: Q6.26.
pub const J_CAM: QFormat = q32(6);
/// Camera rows of h and z - h: Q14.18.
pub const H_CAM: QFormat = q32(14);
/// Camera rows of C: Q17.15.
pub const C_CAM: QFormat = q32(17);
/// Diagonals of Qx and Qz (`i64`): Q2.62.
pub const VARIANCE: QFormat = QFormat { word_bits: 64, frac_bits: 62 };
/// |q|^2 as an exact `i64` sum of Q2.30 squares: Q4.60.
const NORM2: QFormat = QFormat { word_bits: 64, frac_bits: 2 * QUAT.frac_bits };

/// Offsets of the state blocks (as `qekf::ekf::model::idx`).
pub mod idx {
    pub const Q: usize = 0;
    pub const OMEGA: usize = 4;
    pub const ALPHA: usize = 7;
    pub const P: usize = 10;
    pub const V: usize = 13;
    pub const A: usize = 16;
    pub const BG: usize = 19;
    pub const BA: usize = 22;
}

/// Rows of the IMU part of a measurement.
pub const IMU_ROWS: usize = 6;

/// The format of state `i`.
pub const fn state_format(i: usize) -> QFormat {
    match i {
        0..=3 => QUAT,
        10..=15 => METRE,
        16..=18 | 22..=24 => ACCEL,
        _ => RATE,
    }
}

/// The format of measurement row `r` (h, z and z - h).
pub const fn meas_format(r: usize) -> QFormat {
    match r {
        0..=2 => RATE,
        3..=5 => ACCEL,
        _ => H_CAM,
    }
}

/// The format of row `r` of C.
pub const fn c_format(r: usize) -> QFormat {
    match r {
        0..=2 => C_GYRO,
        3..=5 => C_ACC,
        _ => C_CAM,
    }
}

/// The state, word `i` in [`state_format`]`(i)`.
pub type State = [i32; N_STATE];
/// A 3-vector of words.
pub type V3 = [i32; 3];
/// A 3x3 matrix of words, row-major.
pub type M3 = [[i32; 3]; 3];

/// Why a host computation has no result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HostError {
    /// [`HostConfig::from_f64`]: the named constant is not finite, out of its domain, or does
    /// not fit its format.
    Config(&'static str),
    /// The named value of a step does not fit its format (or an exact sum left `i64`).
    Range(&'static str),
}

impl fmt::Display for HostError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            HostError::Config(what) => write!(f, "setup constant {what} does not fit its fixed-point format"),
            HostError::Range(what) => write!(f, "{what} is outside its fixed-point format"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for HostError {}

/// An exact sum of terms `c * raw * 2^-frac`, held in an `i64` at [`Sum::at`]'s fraction bits.
///
/// Terms are aligned by exact left shifts (a term with more fraction bits than the sum is a
/// bug: debug builds panic), `c` is a power of two with a sign (1, -1, 2, -2, 4, ...), products
/// of two `i32` words are exact in `i64`, and leaving the `i64` range is remembered. [`round`]
/// is the one rounding (qformat Q4, `Nearest`) and fails on any overflow.
///
/// [`round`]: Sum::round
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sum {
    value: i64,
    frac: i32,
    overflowed: bool,
}

impl Sum {
    /// An empty sum at `frac` fraction bits.
    pub const fn at(frac: i32) -> Sum {
        Sum { value: 0, frac, overflowed: false }
    }

    /// Adds `c * raw * 2^-frac`.
    pub fn add(mut self, c: i32, raw: i64, frac: i32) -> Sum {
        debug_assert!(c != 0 && c.unsigned_abs().is_power_of_two());
        let shift = self.frac - frac + c.unsigned_abs().trailing_zeros() as i32;
        debug_assert!((0..63).contains(&shift), "term not alignable without rounding");
        let signed = if c < 0 { raw.checked_neg() } else { Some(raw) };
        let term = signed.and_then(|r| Some(r << shift).filter(|t| t >> shift == r));
        match term.and_then(|t| self.value.checked_add(t)) {
            Some(v) => self.value = v,
            None => self.overflowed = true,
        }
        self
    }

    /// Adds `c * a * b` (fraction bits `fa + fb`).
    pub fn mac(self, c: i32, a: i32, fa: i32, b: i32, fb: i32) -> Sum {
        self.add(c, i64::from(a) * i64::from(b), fa + fb)
    }

    /// Adds `c * (a . b)`.
    pub fn dot(self, c: i32, a: &[i32], fa: i32, b: &[i32], fb: i32) -> Sum {
        a.iter().zip(b).fold(self, |s, (&x, &y)| s.mac(c, x, fa, y, fb))
    }

    /// Adds `c * (a x b)_i`.
    pub fn cross(self, c: i32, i: usize, a: &V3, fa: i32, b: &V3, fb: i32) -> Sum {
        let (j, k) = ((i + 1) % 3, (i + 2) % 3);
        self.mac(c, a[j], fa, b[k], fb).mac(-c, a[k], fa, b[j], fb)
    }

    /// The exact sum, or `None` if it left the `i64` range.
    pub fn value(&self) -> Option<i64> {
        (!self.overflowed).then_some(self.value)
    }

    pub fn frac(&self) -> i32 {
        self.frac
    }

    /// The sum rounded to the nearest word of the `i32` format `to` (qformat Q4).
    pub fn round(self, to: QFormat, what: &'static str) -> Result<i32, HostError> {
        debug_assert_eq!(to.word_bits, 32);
        let (raw, out) = requantize_i64(self.value, self.frac, to, Rounding::Nearest, Overflow::Saturate);
        if out || self.overflowed {
            Err(HostError::Range(what))
        } else {
            Ok(raw as i32)
        }
    }
}

/// `[f(0), .., f(N - 1)]`, or the first error.
fn build<T: Copy + Default, const N: usize>(mut f: impl FnMut(usize) -> Result<T, HostError>) -> Result<[T; N], HostError> {
    let mut out = [T::default(); N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = f(i)?;
    }
    Ok(out)
}

fn v3(x: &State, at: usize) -> V3 {
    [x[at], x[at + 1], x[at + 2]]
}

fn col<const N: usize>(m: &[[i32; N]; 3], j: usize) -> V3 {
    [m[0][j], m[1][j], m[2][j]]
}

/// 1 in `f`.
const fn one(f: QFormat) -> i32 {
    1 << f.frac_bits
}

/// Which Jacobian of the gyro rows (as `qekf::ekf::model::Variant`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Variant {
    /// The published code's d h_gyro / d omega = R_imu R(q)^T.
    Published,
    /// The true derivative, R_imu.
    Corrected,
}

/// The setup constants as loaded (`setup.toml`), for [`HostConfig::from_f64`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SetupF64 {
    pub ts: f64,
    pub gravity: [f64; 3],
    pub r_imu: [[f64; 3]; 3],
    pub o_imu: [f64; 3],
    pub k_int: [[f64; 3]; 3],
    pub r_cam: [[f64; 3]; 3],
    pub markers: [[f64; 3]; 4],
    pub qx_diag: [f64; N_STATE],
    pub qz_diag: [f64; N_MEAS],
}

/// The setup constants in fixed point (each rounded to nearest once, at start-up).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HostConfig {
    /// Ts (s) in [`A`].
    pub ts: i32,
    /// g (m/s^2) in [`ACCEL`].
    pub gravity: V3,
    /// R_imu in [`QUAT`].
    pub r_imu: M3,
    /// o_imu (m) in [`METRE`].
    pub o_imu: V3,
    /// K_int R_cam (the product taken in f64) in [`KR`].
    pub k_rcam: M3,
    /// Marker positions xi_i (m) in [`METRE`].
    pub markers: [V3; 4],
    /// diag Qx in [`VARIANCE`].
    pub qx_diag: [i64; N_STATE],
    /// diag Qz in [`VARIANCE`].
    pub qz_diag: [i64; N_MEAS],
}

impl HostConfig {
    /// Rounds every constant to its format; an error names the first one that is not finite,
    /// does not fit, or is out of its domain (Ts <= 0, a negative variance).
    pub fn from_f64(s: &SetupF64) -> Result<HostConfig, HostError> {
        fn word(v: f64, f: QFormat, what: &'static str) -> Result<i64, HostError> {
            match f.from_f64(v, Rounding::Nearest) {
                Ok((raw, false)) => Ok(raw),
                _ => Err(HostError::Config(what)),
            }
        }
        let w32 = |v: f64, f: QFormat, what| word(v, f, what).map(|r| r as i32);
        let v3 = |v: &[f64; 3], f, what| build(|i| w32(v[i], f, what));
        let m3 = |m: &[[f64; 3]; 3], f, what| build(|i| v3(&m[i], f, what));
        let kr: [[f64; 3]; 3] = core::array::from_fn(|i| core::array::from_fn(|j| (0..3).map(|k| s.k_int[i][k] * s.r_cam[k][j]).sum()));
        let var = |v: f64, what| {
            if v >= 0.0 {
                word(v, VARIANCE, what)
            } else {
                Err(HostError::Config(what))
            }
        };
        if s.ts <= 0.0 {
            return Err(HostError::Config("ts"));
        }
        Ok(HostConfig {
            ts: w32(s.ts, A, "ts")?,
            gravity: v3(&s.gravity, ACCEL, "gravity")?,
            r_imu: m3(&s.r_imu, QUAT, "r_imu")?,
            o_imu: v3(&s.o_imu, METRE, "o_imu")?,
            k_rcam: m3(&kr, KR, "k_int r_cam")?,
            markers: build(|i| v3(&s.markers[i], METRE, "markers"))?,
            qx_diag: build(|i| var(s.qx_diag[i], "qx_diag"))?,
            qz_diag: build(|i| var(s.qz_diag[i], "qz_diag"))?,
        })
    }
}

/// The non-zeros of A = I + Ts Ac (eqs. 19-20), in [`A`]: rows 0..4, columns 0..7 depend on
/// the state (I + Ts Fw, Ts Gq); the rest is 1 on the diagonal and Ts at (i, i + 3) for the
/// omega, p and v rows. [`Transition::get`] reads any entry.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Transition {
    pub ts: i32,
    pub q_rows: [[i32; 7]; 4],
}

impl Transition {
    /// `A[i][j]` in [`A`] (0 off the structure).
    pub fn get(&self, i: usize, j: usize) -> i32 {
        match i {
            0..=3 if j < 7 => self.q_rows[i][j],
            _ if i == j => one(A),
            4..=6 | 10..=15 if j == i + 3 => self.ts,
            _ => 0,
        }
    }
}

/// The state transition f(x) of eq. (17) (before normalising q) and its Jacobian A at x.
///
/// The words of [`predict_exact`], through the fast path ([`crate::lean`]) whenever it applies.
pub fn predict(x: &State, cfg: &HostConfig) -> Result<(State, Transition), HostError> {
    let (mut out, mut a) = (*x, Transition { ts: cfg.ts, q_rows: [[0; 7]; 4] });
    predict_into(&mut out, &mut a, x, cfg).map(|()| (out, a))
}

/// [`predict`] into `out` and `a` (for a caller that keeps them across steps: no by-value
/// return); on an error they are partly written.
pub fn predict_into(out: &mut State, a: &mut Transition, x: &State, cfg: &HostConfig) -> Result<(), HostError> {
    match crate::lean::predict_into(out, a, x, cfg) {
        Some(()) => Ok(()),
        None => {
            (*out, *a) = predict_exact(x, cfg)?;
            Ok(())
        }
    }
}

/// [`predict`] in the generic exact arithmetic of [`Sum`] (the reference of the fast path).
pub fn predict_exact(x: &State, cfg: &HostConfig) -> Result<(State, Transition), HostError> {
    let fa = A.frac_bits;
    // Ts v / 2 in A: Ts at fa + 1 fraction bits means Ts / 2.
    let half_ts = |v: i32, f: QFormat| Sum::at(fa + 1 + f.frac_bits).mac(1, cfg.ts, fa + 1, v, f.frac_bits).round(A, "A");
    let neg = |v: i32| v.checked_neg().ok_or(HostError::Range("A"));
    let [n, a, b, c]: [i32; 4] = build(|k| half_ts(x[idx::Q + k], QUAT))?;
    let [wx, wy, wz]: V3 = build(|k| half_ts(x[idx::OMEGA + k], RATE))?;
    let one = one(A);
    // [I + Ts Fw | Ts Gq], Fw = 0.5 [[0, -w^T], [w, -S(w)]], Gq = 0.5 [[-e^T], [eta I + S(e)]].
    let q_rows = [
        [one, neg(wx)?, neg(wy)?, neg(wz)?, neg(a)?, neg(b)?, neg(c)?],
        [wx, one, wz, neg(wy)?, n, neg(c)?, b],
        [wy, neg(wz)?, one, wx, c, n, neg(a)?],
        [wz, wy, neg(wx)?, one, neg(b)?, a, n],
    ];
    let qf = QUAT.frac_bits;
    let mut out = *x;
    for (i, row) in q_rows.iter().enumerate() {
        // f is linear in q: q' = (I + Ts Fw) q.
        out[idx::Q + i] = Sum::at(fa + qf).dot(1, &row[..4], fa, &x[..4], qf).round(QUAT, "f(q)")?;
    }
    for i in (idx::OMEGA..idx::OMEGA + 3).chain(idx::P..idx::V + 3) {
        let (fi, fj) = (state_format(i), state_format(i + 3).frac_bits);
        let s = Sum::at(fa + fj).add(1, x[i].into(), fi.frac_bits).mac(1, cfg.ts, fa, x[i + 3], fj);
        out[i] = s.round(fi, "f(x)")?;
    }
    Ok((out, Transition { ts: cfg.ts, q_rows }))
}

/// q <- q / |q| (floor square root, floor reciprocal, one rounding per component). On an
/// error (|q| outside [0.5, 2)) x is unchanged.
pub fn normalise_quaternion(x: &mut State) -> Result<(), HostError> {
    match crate::lean::normalise(&x[idx::Q..idx::Q + 4]) {
        Some(unit) => {
            x[idx::Q..idx::Q + 4].copy_from_slice(&unit);
            Ok(())
        }
        None => normalise_quaternion_exact(x),
    }
}

/// [`normalise_quaternion`] in the generic exact arithmetic (the reference of the fast path).
pub fn normalise_quaternion_exact(x: &mut State) -> Result<(), HostError> {
    let qf = QUAT.frac_bits;
    let q = &x[idx::Q..idx::Q + 4];
    let norm2 = Sum::at(2 * qf).dot(1, q, qf, q, qf).value().ok_or(HostError::Range("|q|^2"))?;
    let norm = sqrt_floor(norm2, NORM2, QUAT).map_err(|_| HostError::Range("|q|"))?;
    let inv = recip_floor(norm, QUAT, QUAT).map_err(|_| HostError::Range("1 / |q|"))? as i32;
    let unit: [i32; 4] = build(|k| Sum::at(2 * qf).mac(1, q[k], qf, inv, qf).round(QUAT, "q / |q|"))?;
    x[idx::Q..idx::Q + 4].copy_from_slice(&unit);
    Ok(())
}

/// R(q) of eq. (2), element-wise as the published code (and `qekf::ekf::model::rot`): each
/// entry is the exact quadratic form rounded once to [`QUAT`].
pub fn rot(q: &[i32; 4]) -> Result<M3, HostError> {
    let f = QUAT.frac_bits;
    let e = |terms: &[(i32, usize, usize)]| terms.iter().fold(Sum::at(2 * f), |s, &(c, a, b)| s.mac(c, q[a], f, q[b], f)).round(QUAT, "R(q)");
    Ok([
        [e(&[(1, 0, 0), (1, 1, 1), (-1, 2, 2), (-1, 3, 3)])?, e(&[(2, 1, 2), (-2, 0, 3)])?, e(&[(2, 1, 3), (2, 0, 2)])?],
        [e(&[(2, 1, 2), (2, 0, 3)])?, e(&[(1, 0, 0), (-1, 1, 1), (1, 2, 2), (-1, 3, 3)])?, e(&[(2, 2, 3), (-2, 0, 1)])?],
        [e(&[(2, 1, 3), (-2, 0, 2)])?, e(&[(2, 2, 3), (2, 0, 1)])?, e(&[(1, 0, 0), (-1, 1, 1), (-1, 2, 2), (1, 3, 3)])?],
    ])
}

/// J(q, u) = 2 [-S(e) u, eta S(u) + W(e, u)] (eq. 32), u with `fu` fraction bits: each entry
/// the exact bilinear form rounded once to `out`.
pub fn j_mat(q: &[i32; 4], u: &V3, fu: i32, out: QFormat) -> Result<[[i32; 4]; 3], HostError> {
    let f = QUAT.frac_bits;
    let e = [q[1], q[2], q[3]];
    build(|i| {
        let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
        build(|col| {
            let s = Sum::at(f + fu);
            let s = match col.checked_sub(1) {
                None => s.cross(-2, i, &e, f, u, fu),
                Some(j) => {
                    // 2 eta S(u)_ij; S(u) row i is 0 at i, -u_i2 at i1, u_i1 at i2.
                    let s = match j {
                        _ if j == i1 => s.mac(-2, q[0], f, u[i2], fu),
                        _ if j == i2 => s.mac(2, q[0], f, u[i1], fu),
                        _ => s,
                    };
                    // 2 W(e, u)_ij = 2 e_i u_j - 4 u_i e_j + 2 (e . u) [i == j].
                    let s = s.mac(2, e[i], f, u[j], fu).mac(-4, e[j], f, u[i], fu);
                    if i == j {
                        s.dot(2, &e, f, u, fu)
                    } else {
                        s
                    }
                }
            };
            s.round(out, "J(q, u)")
        })
    })
}

/// W(y, u) = y u^T - 2 u y^T + (y . u) I (eq. 33), rounded once per entry to `out`.
fn w_mat(y: &V3, fy: i32, u: &V3, fu: i32, out: QFormat) -> Result<M3, HostError> {
    build(|i| {
        build(|j| {
            let s = Sum::at(fy + fu).mac(1, y[i], fy, u[j], fu).mac(-2, u[i], fu, y[j], fy);
            (if i == j { s.dot(1, y, fy, u, fu) } else { s }).round(out, "W(omega, o_imu)")
        })
    })
}

/// h(x) and the non-zeros of C = dh/dx (`ALGORITHM.md` steps 7-10) over the first `rows` rows
/// (6 without markers, 14 with); h row r in [`meas_format`]`(r)`, C row r in [`c_format`]`(r)`.
/// Every entry off the coprocessor's structure (`program::H_STRUCTURE`) is zero, and so are
/// the unused rows of [`linearise`]'s result ([`linearise_into`] leaves them as they were).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Linearisation {
    pub rows: usize,
    pub h: [i32; N_MEAS],
    pub c: [[i32; N_STATE]; N_MEAS],
}

/// h(x) and C at x; `markers` are the pixels (u, v) of the four markers in [`PIXEL`] (`None`:
/// the 6 IMU rows only).
///
/// The words of [`linearise_exact`], through the fast path ([`crate::lean`]) whenever it applies.
pub fn linearise(x: &State, cfg: &HostConfig, variant: Variant, markers: Option<&[[i32; 2]; 4]>) -> Result<Linearisation, HostError> {
    let mut lin = Linearisation { rows: 0, h: [0; N_MEAS], c: [[0; N_STATE]; N_MEAS] };
    linearise_into(&mut lin, x, cfg, variant, markers).map(|()| lin)
}

/// [`linearise`] in place, for a caller that keeps one [`Linearisation`] across steps (the
/// filter: no 1.4 kB zeroing and copy per step). `lin`'s entries off `program::H_STRUCTURE`
/// must be zero; they stay so. The first `lin.rows` rows are [`linearise`]'s; the rows past
/// them keep what they held (the camera rows of an earlier step). On an error `lin` is
/// partly written (its entries off the structure still zero).
pub fn linearise_into(
    lin: &mut Linearisation,
    x: &State,
    cfg: &HostConfig,
    variant: Variant,
    markers: Option<&[[i32; 2]; 4]>,
) -> Result<(), HostError> {
    match crate::lean::linearise(lin, x, cfg, variant, markers) {
        Some(()) => Ok(()),
        None => {
            let exact = linearise_exact(x, cfg, variant, markers)?;
            lin.rows = exact.rows;
            lin.h[..exact.rows].copy_from_slice(&exact.h[..exact.rows]);
            lin.c[..exact.rows].copy_from_slice(&exact.c[..exact.rows]);
            Ok(())
        }
    }
}

/// The entry (r, j) of C when it is the same at every state: 1 in the bias columns (b_g of
/// the gyro rows, b_a of the accelerometer rows) and, with [`Variant::Corrected`], R_imu in
/// the gyro rows' omega columns; `None` for an entry that depends on the state (or is off
/// the structure). [`linearise`] writes exactly these words there.
pub fn c_constant(cfg: &HostConfig, variant: Variant, r: usize, j: usize) -> Option<i32> {
    match r {
        0..=2 if j == idx::BG + r => Some(one(C_GYRO)),
        0..=2 if variant == Variant::Corrected && (idx::OMEGA..idx::OMEGA + 3).contains(&j) => Some(cfg.r_imu[r][j - idx::OMEGA]),
        3..=5 if j == idx::BA + r - 3 => Some(one(C_ACC)),
        _ => None,
    }
}

/// [`linearise`] in the generic exact arithmetic of [`Sum`] (the reference of the fast path).
pub fn linearise_exact(x: &State, cfg: &HostConfig, variant: Variant, markers: Option<&[[i32; 2]; 4]>) -> Result<Linearisation, HostError> {
    let (qf, wf, mf, af) = (QUAT.frac_bits, RATE.frac_bits, METRE.frac_bits, ACCEL.frac_bits);
    let (uf, juf, wof) = (U_ACC.frac_bits, J_ACC.frac_bits, W_OMEGA.frac_bits);
    let q = [x[0], x[1], x[2], x[3]];
    let (w, wa, acc) = (v3(x, idx::OMEGA), v3(x, idx::ALPHA), v3(x, idx::A));
    let o = &cfg.o_imu;
    let r = rot(&q)?;
    // R_imu R(q)^T: entry (i, j) = R_imu row i . R row j.
    let r_rt: M3 = build(|i| build(|j| Sum::at(2 * qf).dot(1, &cfg.r_imu[i], qf, &r[j], qf).round(QUAT, "R_imu R(q)^T")))?;
    // u_acc = a + g + w x (w x o) + alpha x o  (Hc o with Hc = S(w) S(w) + S(alpha)).
    let wo: V3 = build(|i| Sum::at(wf + mf).cross(1, i, &w, wf, o, mf).round(METRE, "omega x o_imu"))?;
    let u: V3 = build(|i| {
        let s = Sum::at(wf + mf).add(1, acc[i].into(), af).add(1, cfg.gravity[i].into(), af);
        s.cross(1, i, &w, wf, &wo, mf).cross(1, i, &wa, wf, o, mf).round(U_ACC, "u_acc")
    })?;
    let j_u = j_mat(&q, &u, uf, J_ACC)?;
    let w_o = w_mat(&w, wf, o, mf, W_OMEGA)?;

    let mut h = [0; N_MEAS];
    let mut c = [[0; N_STATE]; N_MEAS];
    for i in 0..3 {
        h[i] = Sum::at(qf + wf).dot(1, &cfg.r_imu[i], qf, &w, wf).add(1, x[idx::BG + i].into(), wf).round(RATE, "h_gyro")?;
        h[3 + i] = Sum::at(qf + uf).dot(1, &r_rt[i], qf, &u, uf).add(1, x[idx::BA + i].into(), af).round(ACCEL, "h_acc")?;
        let gyro_dw = match variant {
            Variant::Published => r_rt[i],
            Variant::Corrected => cfg.r_imu[i],
        };
        c[i][idx::OMEGA..idx::OMEGA + 3].copy_from_slice(&gyro_dw); // QUAT is C_GYRO
        c[i][idx::BG + i] = one(C_GYRO);

        let row = &mut c[3 + i];
        let acc_c = |s: Sum| s.round(C_ACC, "C_acc");
        for j in 0..4 {
            let s = Sum::at(qf + juf).dot(1, &cfg.r_imu[i], qf, &col(&j_u, j), juf);
            row[idx::Q + j] = acc_c(s)?;
        }
        for j in 0..3 {
            let s = Sum::at(qf + wof).dot(1, &r_rt[i], qf, &col(&w_o, j), wof);
            row[idx::OMEGA + j] = acc_c(s)?;
            // -R_imu R^T S(o): row i is o x (row i of R_imu R^T).
            row[idx::ALPHA + j] = acc_c(Sum::at(mf + qf).cross(1, j, o, mf, &r_rt[i], qf))?;
            row[idx::A + j] = acc_c(Sum::at(qf).add(1, r_rt[i][j].into(), qf))?;
        }
        row[idx::BA + i] = one(C_ACC);
    }
    let Some(markers) = markers else {
        return Ok(Linearisation { rows: IMU_ROWS, h, c });
    };

    let (pf, kf, bf, jf) = (PIXEL.frac_bits, KR.frac_bits, B.frac_bits, J_CAM.frac_bits);
    let (p, kr) = (v3(x, idx::P), &cfg.k_rcam);
    for (m, (&[pu, pv], xi)) in markers.iter().zip(&cfg.markers).enumerate() {
        let d: V3 = build(|k| Sum::at(mf).add(1, xi[k].into(), mf).add(-1, p[k].into(), mf).round(METRE, "xi - p"))?;
        // The first two rows of S([u, v, 1]) K_int R_cam: v KR_2 - KR_1 and KR_0 - u KR_2.
        let b: [V3; 2] = [
            build(|j| Sum::at(pf + kf).mac(1, pv, pf, kr[2][j], kf).add(-1, kr[1][j].into(), kf).round(B, "B"))?,
            build(|j| Sum::at(pf + kf).add(1, kr[0][j].into(), kf).mac(-1, pu, pf, kr[2][j], kf).round(B, "B"))?,
        ];
        let rtd: V3 = build(|j| Sum::at(qf + mf).dot(1, &col(&r, j), qf, &d, mf).round(METRE, "R(q)^T d"))?;
        let j_d = j_mat(&q, &d, mf, J_CAM)?;
        for (k, bk) in b.iter().enumerate() {
            let row = IMU_ROWS + 2 * m + k;
            h[row] = Sum::at(bf + mf).dot(1, bk, bf, &rtd, mf).round(H_CAM, "h_cam")?;
            for j in 0..4 {
                c[row][idx::Q + j] = Sum::at(bf + jf).dot(1, bk, bf, &col(&j_d, j), jf).round(C_CAM, "C_cam")?;
            }
            for j in 0..3 {
                // -B R(q)^T: entry (k, j) is -(B row k . R row j).
                c[row][idx::P + j] = Sum::at(bf + qf).dot(-1, bk, bf, &r[j], qf).round(C_CAM, "C_cam")?;
            }
        }
    }
    Ok(Linearisation { rows: N_MEAS, h, c })
}

/// z - h over `lin.rows` rows (0 beyond), in [`meas_format`]; `z_imu` is the gyro (in
/// [`RATE`]) and accelerometer (in [`ACCEL`]) sample; the camera measurement is 0 (eq. 22).
pub fn innovation(lin: &Linearisation, z_imu: &[i32; IMU_ROWS]) -> Result<[i32; N_MEAS], HostError> {
    // Exact in an i64; the difference must fit the row's i32 word.
    let mut out = [0; N_MEAS];
    for (r, o) in out.iter_mut().enumerate().take(lin.rows) {
        let z = z_imu.get(r).copied().unwrap_or(0);
        *o = i32::try_from(i64::from(z) - i64::from(lin.h[r])).map_err(|_| HostError::Range("z - h"))?;
    }
    Ok(out)
}
