//! The fast path of [`crate::host`]: the same words as its exact `Sum` code, bit for bit, with
//! every format and shift known at compile time, products accumulated in wrapping `i64`
//! (`SMULL`/`SMLAL` on the Cortex-M3) and each rounding a constant shift.
//!
//! # Why wrapping sums are exact here
//!
//! Two's-complement addition is exact modulo 2^64, so an `i64` sum equals the exact sum
//! whenever the exact (final) sum lies in the `i64` range, whatever its partial sums do. The
//! fast path only runs when every operand is bounded ([`X`] for the inputs, [`Q_MAX`] for the
//! quaternion, [`LIM`] for every word it computes: each rounding checks its result against
//! `LIM`), and under those bounds every exact sum stays below 2^63 in magnitude. In units of
//! 2^60 (X X = 1, X LIM = 1.5, LIM LIM = 2.25, Q X = 1.25, Q LIM = 1.875, Q Q = 1.5625), the
//! largest sums are: R(q) diagonal 4 Q Q = 6.25; R_imu R^T 3 X LIM = 4.5; u_acc
//! (a + g) + omega x (omega x o) + alpha x o = 2 + 3 + 2 = 7; J(q, u) / 2 (all its coefficients
//! are even: the sum of c/2 rounds one bit earlier, the same word) 4 Q LIM = 7.5; h_acc
//! 3 LIM LIM + b_a = 7.25; every other dot of three LIM words 6.75; f(q) 4 LIM Q = 7.5; all < 8.
//!
//! Anything outside those bounds (an input, or a computed word above `LIM`, including a value
//! the exact code would reject) returns `None`, and `host` reruns its exact code, which gives
//! the result or the named error. So the fast path changes no word and no error: it only
//! skips the runtime alignment, overflow bookkeeping and generic rounding of `Sum` on the
//! states the filter meets (`tests/host_share.rs` and `crates/qekf-core/tests/host.rs` check
//! the public functions, which take this path whenever it applies; the latter also checks it
//! against the exact code directly, at random and extreme inputs).

use crate::host::{
    self, idx, HostConfig, Linearisation, State, Transition, Variant, A, ACCEL, B, C_ACC, C_CAM, H_CAM, IMU_ROWS, J_ACC, J_CAM, KR, METRE, PIXEL,
    QUAT, RATE, U_ACC, V3, W_OMEGA,
};
use crate::program::N_MEAS;

/// Bound on every input word (|v| <= 2^30: half of its format's range).
pub const X: u32 = 1 << 30;
/// Bound on the quaternion's components (1.25 in [`QUAT`]).
pub const Q_MAX: u32 = 5 << 28;
/// Bound on every word the fast path computes (3/4 of the `i32` range).
pub const LIM: u32 = 3 << 29;

const QF: u32 = QUAT.frac_bits as u32;
const WF: u32 = RATE.frac_bits as u32;
const MF: u32 = METRE.frac_bits as u32;
const AF: u32 = ACCEL.frac_bits as u32;
const FA: u32 = A.frac_bits as u32;

/// The exact product.
#[inline(always)]
fn m(a: i32, b: i32) -> i64 {
    i64::from(a) * i64::from(b)
}

/// `v * 2^-s` rounded to nearest, half away from zero (qformat Q4), if within `LIM`
/// (`-LIM <= word < LIM`; 1 <= s <= 62, |v| < 2^63 - 2^62).
#[inline(always)]
fn rnd(v: i64, s: u32) -> Option<i32> {
    // t = v + 2^(s-1) - [v < 0] (no overflow for such v); the word is t >> s.
    let t = v + ((1i64 << (s - 1)) + (v >> 63));
    let hi = (t >> 32) as i32;
    if s >= 35 {
        // |t| < 2^63: |t >> s| < 2^28 < LIM.
        return Some(hi >> (s - 32));
    }
    if s >= 3 {
        // LIM = 3 2^29: t >> s is in [-LIM, LIM) iff t >> (s + 29) = hi >> (s - 3) is in
        // [-3, 3) (one compare for both the i32 range and LIM).
        if ((hi >> (s - 3)) + 3) as u32 >= 6 {
            return None;
        }
        // (In 32-bit halves: written as `(t >> s) as i32`, LLVM keeps the word as an i64 and
        // later products become 64 x 64-bit multiplies.)
        return Some(if s >= 32 { hi >> (s - 32) } else { ((t as u32 >> s) | ((hi as u32) << (32 - s))) as i32 });
    }
    // t >> s fits an i32 iff bits 31 + s.. of t are all sign: hi >> (s - 1) is 0 or -1.
    if ((hi >> (s - 1)) as u32).wrapping_add(1) > 1 {
        return None;
    }
    let r = ((t as u32 >> s) | ((hi as u32) << (32 - s))) as i32;
    ((r as u32).wrapping_add(LIM) < 2 * LIM).then_some(r)
}

/// Whether every word is within `bound`.
#[inline(always)]
fn within(words: &[i32], bound: u32) -> bool {
    words.iter().fold(0, |m, v| m.max(v.unsigned_abs())) <= bound
}

#[inline(always)]
fn dot3(a: &V3, b: &V3) -> i64 {
    m(a[0], b[0]).wrapping_add(m(a[1], b[1])).wrapping_add(m(a[2], b[2]))
}

/// `(a x b)_i`.
#[inline(always)]
fn cross(i: usize, a: &V3, b: &V3) -> i64 {
    let (j, k) = ((i + 1) % 3, (i + 2) % 3);
    m(a[j], b[k]).wrapping_sub(m(a[k], b[j]))
}

/// [`host::predict`].
pub fn predict(x: &State, cfg: &HostConfig) -> Option<(State, Transition)> {
    let (mut out, mut a) = (*x, Transition { ts: cfg.ts, q_rows: [[0; 7]; 4] });
    predict_into(&mut out, &mut a, x, cfg).map(|()| (out, a))
}

/// [`predict`] into `out` and `trans` (no by-value return of the 216 bytes: ~0.5k instructions
/// of copies on the Cortex-M3); `None` leaves them partly written.
pub fn predict_into(out: &mut State, trans: &mut Transition, x: &State, cfg: &HostConfig) -> Option<()> {
    if !within(&x[..4], Q_MAX) || !within(&x[idx::OMEGA..idx::OMEGA + 3], X) {
        return None;
    }
    // Ts v / 2 in A: the product at FA + 1 + F(v) fraction bits.
    let ts = cfg.ts;
    let hq = |v: i32| rnd(m(ts, v), 1 + QF);
    let hw = |v: i32| rnd(m(ts, v), 1 + WF);
    let (n, a, b, c) = (hq(x[0])?, hq(x[1])?, hq(x[2])?, hq(x[3])?);
    let (wx, wy, wz) = (hw(x[4])?, hw(x[5])?, hw(x[6])?);
    let one = 1 << FA;
    let q_rows = [[one, -wx, -wy, -wz, -a, -b, -c], [wx, one, wz, -wy, n, -c, b], [wy, -wz, one, wx, c, n, -a], [wz, wy, -wx, one, -b, a, n]];
    out.copy_from_slice(x);
    for (o, row) in out[..4].iter_mut().zip(&q_rows) {
        let s = m(row[0], x[0]).wrapping_add(m(row[1], x[1])).wrapping_add(m(row[2], x[2])).wrapping_add(m(row[3], x[3]));
        *o = rnd(s, FA)?;
    }
    // x_i + Ts x_{i+3} at FA + F(x_{i+3}): |x_i 2^29| + |Ts x| < 2^60 + 2^62 for any words.
    // omega (RATE) + Ts alpha (RATE), p (METRE) + Ts v (METRE): shift FA; v + Ts a (ACCEL).
    for i in (idx::OMEGA..idx::OMEGA + 3).chain(idx::P..idx::P + 3) {
        out[i] = rnd((i64::from(x[i]) << FA) + m(ts, x[i + 3]), FA)?;
    }
    for i in idx::V..idx::V + 3 {
        out[i] = rnd((i64::from(x[i]) << (FA + AF - MF)) + m(ts, x[i + 3]), FA + AF - MF)?;
    }
    *trans = Transition { ts, q_rows };
    Some(())
}

/// The pieces of [`host::normalise_quaternion`]: q / |q| (floor square root, floor
/// reciprocal, one rounding per component), or `None` (the exact code decides).
pub fn normalise(q: &[i32]) -> Option<[i32; 4]> {
    if !within(q, Q_MAX) {
        return None;
    }
    // |q|^2 <= 6.25 2^60: exact in an i64 (Q4.60), and sqrt_floor(., Q4.60, Q2.30) is its
    // integer square root; recip_floor(n, Q2.30, Q2.30) = floor(2^60 / n).
    let norm2 = (m(q[0], q[0]) + m(q[1], q[1]) + m(q[2], q[2]) + m(q[3], q[3])) as u64;
    let n = isqrt_near_one(norm2).unwrap_or_else(|| norm2.isqrt());
    // n in (2^29, 2^31): the reciprocal is below 2^31 (no overflow) and |q| in (0.5, 2).
    if n <= 1 << 29 || n >= 1 << 31 {
        return None;
    }
    let inv = recip_near_one(n as u32).unwrap_or_else(|| ((1u64 << 60) / n) as u32) as i32;
    let mut out = [0; 4];
    for (o, &v) in out.iter_mut().zip(q) {
        *o = rnd(m(v, inv), QF)?;
    }
    Some(out)
}

/// floor(sqrt(n2)) for |n2 / 2^60 - 1| <= 1/4 (a quaternion near unit norm: after a
/// prediction at Ts = 1.2 s and a rate of 0.1 rad/s it is off by ~2^-8, after an update by up
/// to ~2^-3 on the vendored trace), else `None`: an estimate within a few units, stepped to the
/// exact floor with squares (`UMULL`) instead of `u64::isqrt`'s two 64-bit divisions. The
/// estimate: for |d| <= 2^-6, sqrt(1 + d) ~ 1 + d/2 - d^2/8 + d^3/16 (off by at most
/// 2^30 5 |d|^4 / 128 + 3 <= 6); beyond, (1 + d) r with r three Newton steps
/// r (3 - (1 + d) r^2) / 2 from 1 - d/2 towards 1 / sqrt(1 + d) (off by at most 3).
#[inline(always)]
fn isqrt_near_one(n2: u64) -> Option<u64> {
    let d = (n2 as i64).wrapping_sub(1 << 60);
    if d.unsigned_abs() > 1 << 58 {
        return None;
    }
    let mut y = if d.unsigned_abs() <= 1 << 54 {
        // d 2^-30 (|.| <= 2^24), then 2^30 + d/2 - d^2/8 + d^3/16 in units of 2^-30.
        let e = (d >> 30) as i32;
        let e2 = i64::from(e) * i64::from(e); // <= 2^48
        let e3 = (e2 >> 30) * i64::from(e); // |.| <= 2^42
        ((1i64 << 30) + i64::from(e >> 1) - (e2 >> 33) + (e3 >> 34)) as u64
    } else {
        // In units of 2^-30: v = 1 + d in [3/4, 5/4], r < 1.2, every product below 2^62.
        let v = (n2 >> 30) as i64;
        let mut r = (3i64 << 29) - (v >> 1);
        for _ in 0..3 {
            let r2 = (r * r) >> 30;
            r = (r * ((3i64 << 30) - ((v * r2) >> 30))) >> 31;
        }
        ((v * r) >> 30) as u64
    };
    while y * y > n2 {
        y -= 1;
    }
    while (y + 1) * (y + 1) <= n2 {
        y += 1;
    }
    Some(y)
}

/// floor(2^60 / n) for |n / 2^30 - 1| <= 1/4, else `None`: an estimate within a few units,
/// stepped to the exact floor with products instead of a 64-bit division. The estimate: for
/// |e| <= 2^-7, 1 / (1 + e) ~ 1 - e + e^2 - e^3 + e^4 (off by at most 2^30 |e|^5 + 4 <= 5);
/// beyond, three Newton steps y (2 - (1 + e) y) from 1 - e (off by at most 3).
#[inline(always)]
fn recip_near_one(n: u32) -> Option<u32> {
    let e = n as i32 - (1 << 30);
    if e.unsigned_abs() > 1 << 28 {
        return None;
    }
    let mut y = if e.unsigned_abs() <= 1 << 23 {
        let e2 = (i64::from(e) * i64::from(e)) >> 30; // <= 2^16
        let e3 = (e2 * i64::from(e)) >> 30; // |.| <= 2^9
        let e4 = (e3 * i64::from(e)) >> 30; // |.| <= 2^2
        ((1i64 << 30) - i64::from(e) + e2 - e3 + e4) as u64
    } else {
        // In units of 2^-30: n in [3/4, 5/4], y < 4/3, every product below 2^62.
        let n = i64::from(n);
        let mut y = (2i64 << 30) - n;
        for _ in 0..3 {
            y = (y * ((2i64 << 30) - ((n * y) >> 30))) >> 30;
        }
        y as u64
    };
    let (n, one) = (u64::from(n), 1u64 << 60);
    while y * n > one {
        y -= 1;
    }
    while (y + 1) * n <= one {
        y += 1;
    }
    Some(y as u32)
}

/// R(q) ([`host::rot`]): diagonal at 60 fraction bits, off-diagonal halved (59).
#[inline(always)]
fn rot(q: &[i32; 4]) -> Option<[V3; 3]> {
    let p = |a: usize, b: usize| m(q[a], q[b]);
    let (n2, a2, b2, c2) = (p(0, 0), p(1, 1), p(2, 2), p(3, 3));
    let d = |s: i64| rnd(s, QF);
    let o = |s: i64| rnd(s, QF - 1);
    Some([
        [d(n2 + a2 - b2 - c2)?, o(p(1, 2) - p(0, 3))?, o(p(1, 3) + p(0, 2))?],
        [o(p(1, 2) + p(0, 3))?, d(n2 - a2 + b2 - c2)?, o(p(2, 3) - p(0, 1))?],
        [o(p(1, 3) - p(0, 2))?, o(p(2, 3) + p(0, 1))?, d(n2 - a2 - b2 + c2)?],
    ])
}

/// J(q, u) ([`host::j_mat`]) with u at `fu` fraction bits, rounded to `out_frac`: every
/// coefficient halved, so the sums round from `QF + fu - 1`.
#[inline(always)]
fn j_mat(q: &[i32; 4], u: &V3, s: u32) -> Option<[[i32; 4]; 3]> {
    let e = [q[1], q[2], q[3]];
    let mut out = [[0; 4]; 3];
    // Row by row with the row a constant, so that every index is one and each row is straight
    // code (a loop over the rows keeps some widened operands across it: 64-bit multiplies).
    j_row::<0>(q, &e, u, s, &mut out[0])?;
    j_row::<1>(q, &e, u, s, &mut out[1])?;
    j_row::<2>(q, &e, u, s, &mut out[2])?;
    Some(out)
}

/// Row `I` of [`j_mat`].
#[inline(always)]
fn j_row<const I: usize>(q: &[i32; 4], e: &V3, u: &V3, s: u32, out: &mut [i32; 4]) -> Option<()> {
    let (i1, i2) = ((I + 1) % 3, (I + 2) % 3);
    // Column 0: -2 (e x u)_i.
    out[0] = rnd(cross(I, e, u).wrapping_neg(), s)?;
    for j in 0..3 {
        // 2 eta S(u)_ij + 2 e_i u_j - 4 e_j u_i + 2 (e . u) [i == j].
        let v = if j == I {
            // 2 e_i u_i - 4 e_i u_i + 2 (e . u) = 2 (e . u - e_i u_i).
            m(e[i1], u[i1]).wrapping_add(m(e[i2], u[i2]))
        } else {
            let eta = if j == i1 { -m(q[0], u[i2]) } else { m(q[0], u[i1]) };
            eta.wrapping_add(m(e[I], u[j])).wrapping_sub(m(e[j], u[I]) << 1)
        };
        out[1 + j] = rnd(v, s)?;
    }
    Some(())
}

/// [`host::linearise`], written into `lin` (its entries off `program::H_STRUCTURE` must be
/// zero: only the structure's entries of the first `lin.rows` rows, `h` and `rows` are
/// written); `None` leaves it partly written. (An out-parameter: returning the 1.4 kB
/// `Linearisation` costs a ~1.2k-instruction copy on the Cortex-M3.)
pub fn linearise(lin: &mut Linearisation, x: &State, cfg: &HostConfig, variant: Variant, markers: Option<&[[i32; 2]; 4]>) -> Option<()> {
    let q = [x[0], x[1], x[2], x[3]];
    let v3 = |at: usize| [x[at], x[at + 1], x[at + 2]];
    let (w, wa, acc, p) = (v3(idx::OMEGA), v3(idx::ALPHA), v3(idx::A), v3(idx::P));
    let (bg, ba) = (v3(idx::BG), v3(idx::BA));
    let flat = |m: &[V3]| m.iter().all(|r| within(r, X));
    let inputs_ok = within(&q, Q_MAX)
        && flat(&[w, wa, acc, p, bg, ba, cfg.o_imu, cfg.gravity])
        && flat(&cfg.r_imu)
        && flat(&cfg.k_rcam)
        && flat(&cfg.markers)
        && markers.is_none_or(|px| px.iter().all(|uv| within(uv, X)));
    if !inputs_ok {
        return None;
    }
    let (o, r_imu) = (&cfg.o_imu, &cfg.r_imu);
    let r = rot(&q)?;
    let mut r_rt = [[0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r_rt[i][j] = rnd(dot3(&r_imu[i], &r[j]), QF)?;
        }
    }
    // omega x o_imu at WF + MF, to METRE.
    let mut wo = [0; 3];
    for i in 0..3 {
        wo[i] = rnd(cross(i, &w, o), WF)?;
    }
    // u_acc at WF + MF (= 56), to U_ACC.
    let uf = U_ACC.frac_bits as u32;
    let mut u = [0; 3];
    for i in 0..3 {
        let s = ((i64::from(acc[i]) + i64::from(cfg.gravity[i])) << (WF + MF - AF)).wrapping_add(cross(i, &w, &wo)).wrapping_add(cross(i, &wa, o));
        u[i] = rnd(s, WF + MF - uf)?;
    }
    let j_u = j_mat(&q, &u, QF + uf - 1 - J_ACC.frac_bits as u32)?;
    // W(omega, o_imu) at WF + MF, to W_OMEGA.
    let wof = W_OMEGA.frac_bits as u32;
    let mut w_o = [[0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let s = if i == j {
                // w_i o_i - 2 o_i w_i + (w . o) = (w . o) - w_i o_i.
                let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
                m(w[i1], o[i1]) + m(w[i2], o[i2])
            } else {
                m(w[i], o[j]) - (m(o[i], w[j]) << 1)
            };
            w_o[i][j] = rnd(s, WF + MF - wof)?;
        }
    }

    lin.rows = IMU_ROWS;
    let caf = C_ACC.frac_bits as u32;
    let one_gyro = 1 << QF; // C_GYRO is QUAT
    for i in 0..3 {
        lin.h[i] = rnd(dot3(&r_imu[i], &w).wrapping_add(i64::from(bg[i]) << QF), QF)?;
        lin.h[3 + i] = rnd(dot3(&r_rt[i], &u).wrapping_add(i64::from(ba[i]) << (QF + uf - AF)), QF + uf - AF)?;
        let gyro = &mut lin.c[i];
        gyro[idx::OMEGA..idx::OMEGA + 3].copy_from_slice(match variant {
            Variant::Published => &r_rt[i],
            Variant::Corrected => &r_imu[i],
        });
        gyro[idx::BG + i] = one_gyro;

        let row = &mut lin.c[3 + i];
        for j in 0..4 {
            let s = m(r_imu[i][0], j_u[0][j]).wrapping_add(m(r_imu[i][1], j_u[1][j])).wrapping_add(m(r_imu[i][2], j_u[2][j]));
            row[idx::Q + j] = rnd(s, QF + J_ACC.frac_bits as u32 - caf)?;
        }
        for j in 0..3 {
            let s = m(r_rt[i][0], w_o[0][j]).wrapping_add(m(r_rt[i][1], w_o[1][j])).wrapping_add(m(r_rt[i][2], w_o[2][j]));
            row[idx::OMEGA + j] = rnd(s, QF + wof - caf)?;
            row[idx::ALPHA + j] = rnd(cross(j, o, &r_rt[i]), MF + QF - caf)?;
            row[idx::A + j] = rnd(r_rt[i][j].into(), QF - caf)?;
        }
        row[idx::BA + i] = 1 << caf;
    }
    let Some(markers) = markers else {
        return Some(());
    };

    let (pf, kf, bf, jf) = (PIXEL.frac_bits as u32, KR.frac_bits as u32, B.frac_bits as u32, J_CAM.frac_bits as u32);
    let (hf, cf) = (H_CAM.frac_bits as u32, C_CAM.frac_bits as u32);
    let kr = &cfg.k_rcam;
    // R(q) columns (R(q)^T rows).
    let rc = [[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]];
    for (mk, (&[pu, pv], xi)) in markers.iter().zip(&cfg.markers).enumerate() {
        let mut d = [0; 3];
        for k in 0..3 {
            let v = i64::from(xi[k]) - i64::from(p[k]);
            if v.unsigned_abs() > u64::from(LIM) {
                return None;
            }
            d[k] = v as i32;
        }
        let mut b = [[0; 3]; 2];
        for j in 0..3 {
            b[0][j] = rnd(m(pv, kr[2][j]) - (i64::from(kr[1][j]) << pf), pf + kf - bf)?;
            b[1][j] = rnd((i64::from(kr[0][j]) << pf) - m(pu, kr[2][j]), pf + kf - bf)?;
        }
        let mut rtd = [0; 3];
        for j in 0..3 {
            rtd[j] = rnd(dot3(&rc[j], &d), QF)?;
        }
        let j_d = j_mat(&q, &d, QF + MF - 1 - jf)?;
        for (k, bk) in b.iter().enumerate() {
            let row = IMU_ROWS + 2 * mk + k;
            lin.h[row] = rnd(dot3(bk, &rtd), bf + MF - hf)?;
            let c = &mut lin.c[row];
            for j in 0..4 {
                let s = m(bk[0], j_d[0][j]).wrapping_add(m(bk[1], j_d[1][j])).wrapping_add(m(bk[2], j_d[2][j]));
                c[idx::Q + j] = rnd(s, bf + jf - cf)?;
            }
            for j in 0..3 {
                c[idx::P + j] = rnd(dot3(bk, &r[j]).wrapping_neg(), bf + QF - cf)?;
            }
        }
    }
    lin.rows = N_MEAS;
    Some(())
}

#[allow(unused)]
fn _formats_are_the_hosts() {
    // The shifts above assume these formats (host's table); a change there must be made here.
    const _: () = assert!(QF == 30 && WF == 28 && MF == 28 && AF == 26 && FA == 29);
    let _ = host::C_GYRO;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `rnd` against its definition in `i128`: nearest (half away from zero), `None` outside
    /// `[-LIM, LIM)`, for every constant shift the fast path may use, at values of every
    /// magnitude and at the edges of the range (ties included).
    #[test]
    fn rnd_is_nearest_within_lim() {
        fn want(v: i64, s: u32) -> Option<i32> {
            let (v, h) = (i128::from(v), 1i128 << (s - 1));
            let r = if v >= 0 { (v + h) >> s } else { -((-v + h) >> s) };
            (-i128::from(LIM) <= r && r < i128::from(LIM)).then_some(r as i32)
        }
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut n = 0;
        macro_rules! check {
            ($($s:literal)*) => {$(
                for i in 0..4000u64 {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    let bound = (1i64 << 62) - 1;
                    let v = match i % 4 {
                        // Near the edges of the range: +-LIM 2^s, +-(LIM +- 1/2) 2^s.
                        0 => {
                            let edge = (i128::from(LIM) << $s) + [0i128, -(1 << ($s - 1)), 1 << ($s - 1)][(i / 4 % 3) as usize];
                            let e = (edge + i128::from((x % 5) as i64 - 2)).clamp(-i128::from(bound), i128::from(bound)) as i64;
                            if i / 12 % 2 == 0 { e } else { -e }
                        }
                        // Ties.
                        1 => (((x as i64) >> (x % 40 + 2 + $s).min(63)) << $s | (1i64 << ($s - 1))).clamp(-bound, bound),
                        _ => ((x as i64) >> (x % 63)).clamp(-bound, bound),
                    };
                    assert_eq!(rnd(v, $s), want(v, $s), "v={v} s={}", $s);
                    n += 1;
                }
            )*};
        }
        check!(1 2 3 4 5 10 19 23 25 26 27 28 29 30 31 32 33 34 35 36 40 50 61 62);
        assert_eq!(n, 24 * 4000);
    }

    /// The near-one square root and reciprocal are `u64::isqrt` and the division wherever
    /// they answer, which is the whole window around 1 (edges included), and only there.
    #[test]
    fn near_one_root_and_reciprocal_are_exact() {
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let (mut roots, mut recips, mut fallbacks) = (0, 0, [0; 2]);
        for i in 0..200_000u64 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            // Offsets from 2^60 of every magnitude up to past the window (2^58), the window's
            // edges (the root's at 2^58, the reciprocal's at 2^58 / 2^30) and those of the
            // series' part of it (2^54, and the reciprocal's near 2^53 / 2^30).
            let off = match i % 6 {
                0 => (1i64 << 58) + (x % 5) as i64 - 2,
                1 => (1i64 << 54) + (x % 5) as i64 - 2,
                2 => (1i64 << 53) + (x % (1 << 31)) as i64 - (1 << 30),
                3 => (1i64 << 58) + (x % (1 << 31)) as i64 - (1 << 30),
                _ => (x as i64) >> (x % 64).max(4),
            };
            let n2 = ((1i64 << 60) + if i % 2 == 0 { off } else { -off }) as u64;
            let want = n2.isqrt();
            match isqrt_near_one(n2) {
                Some(y) => {
                    assert_eq!(y, want, "sqrt {n2}");
                    roots += 1;
                }
                None => {
                    assert!(n2.abs_diff(1 << 60) > 1 << 58);
                    fallbacks[0] += 1;
                }
            }
            let n = ((1i64 << 30) + (off >> 30)) as u32;
            match recip_near_one(n) {
                Some(r) => {
                    assert_eq!(u64::from(r), (1u64 << 60) / u64::from(n), "1 / {n}");
                    recips += 1;
                }
                None => {
                    assert!(n.abs_diff(1 << 30) > 1 << 28);
                    fallbacks[1] += 1;
                }
            }
        }
        assert!(roots > 100_000 && recips > 100_000, "{roots} {recips}");
        assert!(fallbacks[0] > 10_000 && fallbacks[1] > 1_000, "past the windows: {fallbacks:?}");
    }
}
