//! The bit-accurate Q-format model: every kernel within an error bound derived from the word
//! length, the rounding mode and the dimension; saturation flagged exactly when a result
//! overflows; a non-positive-definite S reported by the Cholesky; the whole replay at 32 bits
//! within 0.01 mm / 0.001 deg of f64.
//!
//! Notation: u_B is the ulp of buffer B's format, rho = 1/2 for Nearest and 1 for Truncate (the
//! error of one write-back, qformat Q9), eps = 2^-(W-3) the relative error of a normalised
//! floor reciprocal (mantissa >= 2^(W-3)). Inputs are quantised first; the bounds compare the
//! fixed program against exact arithmetic on the same quantised inputs (computed in f64, whose
//! own error, ~1e-15 relative, is far below every bound and covered by a 1e-12 slack).

use proptest::prelude::*;
use qekf::ekf::{self, model::StateMat, CovarianceEngine, EngineError, F64Published, Filter, LossPolicy, Measurement, Variant};
use qekf::qmodel::program::{self, MacCounts, Memory, A_STRUCTURE, H_STRUCTURE};
use qekf::qmodel::{Buf, FixedArith, FixedEngine, Ranges, UpdateForm};
use qekf::setup::Setup;
use qekf::sweep::{self, SweepConfig};
use qekf::trace::Trace;
use qekf::{N_MEAS, N_STATE};
use qekf_core::qformat::{QFormat, Rounding};

/// One format for every buffer: Q(int_bits).(W - int_bits), wide enough for the random inputs.
fn uniform_arith(w: u32, int_bits: i32, rounding: Rounding) -> FixedArith {
    let f = QFormat::new(w, w as i32 - int_bits).unwrap();
    FixedArith::new([f; Buf::COUNT], rounding)
}

fn rho(r: Rounding) -> f64 {
    match r {
        Rounding::Nearest => 0.5,
        Rounding::Truncate => 1.0,
    }
}

#[derive(Debug, Clone)]
struct Problem {
    /// lower-triangular factor of P (P = B B^T / 25 + 0.05 I: well conditioned, |P_ij| < 1)
    b: Vec<f64>,
    a_vals: Vec<f64>,
    q: Vec<f64>,
    h_vals: Vec<f64>,
    nu: Vec<f64>,
}

fn problem() -> impl Strategy<Value = Problem> {
    (
        prop::collection::vec(-0.2f64..0.2, N_STATE * N_STATE),
        prop::collection::vec(-0.3f64..0.3, N_STATE * N_STATE),
        prop::collection::vec(0.0f64..0.1, N_STATE),
        prop::collection::vec(-1.0f64..1.0, N_MEAS * N_STATE),
        prop::collection::vec(-2.0f64..2.0, N_MEAS),
    )
        .prop_map(|(b, a_vals, q, h_vals, nu)| Problem { b, a_vals, q, h_vals, nu })
}

fn rounding() -> impl Strategy<Value = Rounding> {
    prop_oneof![Just(Rounding::Nearest), Just(Rounding::Truncate)]
}

/// Loads the quantised problem into a fixed memory; returns it with the real values of the
/// same words.
fn load(x: &mut FixedArith, p: &Problem) -> (Memory<i64, qekf::qmodel::arith::Recip>, Memory<f64, f64>) {
    let mut m = Memory::<i64, _>::default();
    let mut f = Memory::<f64, f64>::default();
    for i in 0..N_STATE {
        for j in 0..=i {
            let mut v = (0..=j).map(|k| p.b[i * N_STATE + k] * p.b[j * N_STATE + k]).sum::<f64>();
            if i == j {
                v += 0.05;
            }
            m.p[i][j] = x.input(Buf::P, v);
            f.p[i][j] = x.value(Buf::P, m.p[i][j]);
        }
    }
    for (i, cols) in A_STRUCTURE.iter().enumerate() {
        for &j in cols.iter() {
            let v = if i == j { 1.0 } else { p.a_vals[i * N_STATE + j] };
            m.a[i][j] = x.input(Buf::A, v);
            f.a[i][j] = x.value(Buf::A, m.a[i][j]);
        }
        m.q[i] = x.input(Buf::Q, p.q[i]);
        f.q[i] = x.value(Buf::Q, m.q[i]);
    }
    for (r, cols) in H_STRUCTURE.iter().enumerate() {
        for &j in cols.iter() {
            m.h[r][j] = x.input(qekf_core::program::h_buf(r), p.h_vals[r * N_STATE + j]);
            f.h[r][j] = x.value(qekf_core::program::h_buf(r), m.h[r][j]);
        }
        m.r[r] = x.input(Buf::R, 1.0);
        f.r[r] = x.value(Buf::R, m.r[r]);
        m.nu[r] = x.input(Buf::Nu, p.nu[r]);
        f.nu[r] = x.value(Buf::Nu, m.nu[r]);
    }
    (m, f)
}

use qekf::qmodel::program::Arith;

const W: u32 = 32;
const INT_BITS: i32 = 8;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// T = A P within rho u_T; P' = T A^T + Q within rho u_P + rho u_T sum_l |A_jl|.
    #[test]
    fn predict_within_its_bound(p in problem(), rnd in rounding()) {
        let mut x = uniform_arith(W, INT_BITS, rnd);
        let u = x.fmt(Buf::P).resolution();
        let (mut m, f) = load(&mut x, &p);
        program::predict(&mut x, &mut m, &mut MacCounts::default());
        prop_assert_eq!(x.stats.total_saturations(), 0);
        let a_s = A_STRUCTURE;
        for i in 0..N_STATE {
            for j in 0..N_STATE {
                let t: f64 = a_s[i].iter().map(|&k| f.a[i][k] * f.p_at(k, j)).sum();
                let err = (x.value(Buf::T, m.t[i][j]) - t).abs();
                prop_assert!(err <= rho(rnd) * u + 1e-12, "T[{i}][{j}]: {err:e}");
            }
        }
        for i in 0..N_STATE {
            for j in 0..=i {
                let exact: f64 = (0..N_STATE).map(|k| (0..N_STATE).map(|l| f.a[i][k] * f.p_at(k, l) * f.a[j][l]).sum::<f64>()).sum::<f64>()
                    + if i == j { f.q[i] } else { 0.0 };
                let bound = rho(rnd) * u + rho(rnd) * u * a_s[j].iter().map(|&l| f.a[j][l].abs()).sum::<f64>() + 1e-12;
                let err = (x.value(Buf::P, m.p[i][j]) - exact).abs();
                prop_assert!(err <= bound, "P'[{i}][{j}]: {err:e} > {bound:e}");
            }
        }
    }

    /// The update kernels: S within rho u_S + rho u_M sum_j |H_rj|; L L^T reproduces the
    /// computed S within rho u_L~ + |num| eps + rho u_L L_jj (off-diagonal) and
    /// rho u_L~ + 2 u_L L_jj + u_L^2 (diagonal); G L^T reproduces M likewise; the symmetric P
    /// update is one dot product (rho u_P); dx = G y within rho u_dx + rho u_y sum_c |G_ic|.
    #[test]
    fn update_kernels_within_their_bounds(p in problem(), rnd in rounding()) {
        let mut x = uniform_arith(W, INT_BITS, rnd);
        let u = x.fmt(Buf::P).resolution();
        let eps = 2f64.powi(-(W as i32 - 3));
        let rh = rho(rnd);
        let (mut m, f) = load(&mut x, &p);
        let before = m.clone();
        program::update(&mut x, &mut m, N_MEAS, UpdateForm::Symmetric, &mut MacCounts::default()).unwrap();
        prop_assert_eq!(x.stats.total_saturations(), 0);
        let h_s = H_STRUCTURE;
        let v = |b: Buf, w: i64| x.value(b, w);
        // M = P H^T: one dot each.
        for i in 0..N_STATE {
            for r in 0..N_MEAS {
                let exact: f64 = h_s[r].iter().map(|&j| f.p_at(i, j) * f.h[r][j]).sum();
                prop_assert!((v(Buf::M, m.m[i][r]) - exact).abs() <= rh * u + 1e-12);
            }
        }
        // S = H M + R against exact H P H^T + R.
        for r in 0..N_MEAS {
            for c in 0..=r {
                let exact: f64 = (0..N_STATE).map(|j| f.h[r][j] * (0..N_STATE).map(|k| f.p_at(j, k) * f.h[c][k]).sum::<f64>()).sum::<f64>() + if r == c { f.r[r] } else { 0.0 };
                let bound = rh * u + rh * u * h_s[r].iter().map(|&j| f.h[r][j].abs()).sum::<f64>() + 1e-12;
                let err = (v(Buf::S, m.s[r][c]) - exact).abs();
                prop_assert!(err <= bound, "S[{r}][{c}]: {err:e} > {bound:e}");
            }
        }
        // Cholesky: backward error against the computed S.
        let l = |i: usize, j: usize| if j <= i { v(Buf::L, m.l[i][j]) } else { 0.0 };
        for i in 0..N_MEAS {
            for j in 0..=i {
                let llt: f64 = (0..=j).map(|k| l(i, k) * l(j, k)).sum();
                let s = v(Buf::S, m.s[i][j]);
                let bound = if i == j {
                    rh * u + 2.0 * u * l(j, j) + u * u
                } else {
                    rh * u + (s.abs() + (0..j).map(|k| (l(i, k) * l(j, k)).abs()).sum::<f64>()) * eps + rh * u * l(j, j)
                } + 1e-12;
                prop_assert!((llt - s).abs() <= bound, "(L L^T)[{i}][{j}] = {llt:e} vs S {s:e}, bound {bound:e}");
            }
        }
        // G L^T = M.
        for i in 0..N_STATE {
            for c in 0..N_MEAS {
                let g = |k: usize| v(Buf::G, m.g[i][k]);
                let glt: f64 = (0..=c).map(|k| g(k) * l(c, k)).sum();
                let mm = v(Buf::M, m.m[i][c]);
                let bound = rh * u + (mm.abs() + (0..c).map(|k| (g(k) * l(c, k)).abs()).sum::<f64>()) * eps + rh * u * l(c, c) + 1e-12;
                prop_assert!((glt - mm).abs() <= bound, "(G L^T)[{i}][{c}]");
            }
        }
        // P <- P - G G^T, one dot each; dx = G y.
        for i in 0..N_STATE {
            for j in 0..=i {
                let exact = v(Buf::P, before.p[i][j]) - (0..N_MEAS).map(|c| v(Buf::G, m.g[i][c]) * v(Buf::G, m.g[j][c])).sum::<f64>();
                prop_assert!((v(Buf::P, m.p[i][j]) - exact).abs() <= rh * u + 1e-12);
            }
            let exact: f64 = (0..N_MEAS).map(|c| v(Buf::G, m.g[i][c]) * v(Buf::Y, m.y[c])).sum();
            prop_assert!((v(Buf::Dx, m.dx[i]) - exact).abs() <= rh * u + 1e-12);
        }
    }

    /// A dot product saturates exactly when its rounded exact value leaves the word.
    #[test]
    fn saturation_flagged_exactly_on_overflow(a in prop::collection::vec(-(1i64 << 20)..(1i64 << 20), 1..30), b in prop::collection::vec(-(1i64 << 20)..(1i64 << 20), 30), rnd in rounding(), w in 12u32..40) {
        let mut x = uniform_arith(w, 2, rnd);
        let f = x.fmt(Buf::T);
        let terms: Vec<(i64, i64)> = a.iter().zip(&b).map(|(&p, &q)| (p.clamp(f.min_raw(), f.max_raw()), q.clamp(f.min_raw(), f.max_raw()))).collect();
        let exact: i128 = terms.iter().map(|&(p, q)| p as i128 * q as i128).sum();
        let s = f.frac_bits; // product frac 2F, out frac F: drop F bits
        let rounded = match rnd {
            Rounding::Truncate => exact >> s,
            Rounding::Nearest => { let half = 1i128 << (s - 1); if exact >= 0 { (exact + half) >> s } else { -((-exact + half) >> s) } }
        };
        let out = x.dot(Buf::T, 0, None, Buf::T, Buf::T, &terms, false);
        let overflow = rounded > f.max_raw() as i128 || rounded < f.min_raw() as i128;
        prop_assert_eq!(x.stats.total_saturations(), overflow as u64);
        if overflow {
            prop_assert_eq!(out, if rounded > 0 { f.max_raw() } else { f.min_raw() });
        } else {
            prop_assert_eq!(out as i128, rounded);
        }
    }
}

/// S = H P H^T + R with a negative R entry is not positive definite: the Cholesky names the
/// first pivot whose Schur complement is not positive, and P is left as it was.
#[test]
fn non_positive_definite_s_is_reported_with_its_pivot() {
    let mut x = uniform_arith(32, 8, Rounding::Nearest);
    let mut mem = Memory::<i64, _>::default();
    for i in 0..N_STATE {
        mem.p[i][i] = x.input(Buf::P, 0.01);
    }
    for r in 0..6 {
        mem.h[r][4 + r % 3] = x.input(Buf::H, 1.0);
        mem.r[r] = x.input(Buf::R, if r == 4 { -1.0 } else { 1.0 });
    }
    let p_before = mem.p;
    let err = program::update(&mut x, &mut mem, 6, UpdateForm::Symmetric, &mut MacCounts::default()).unwrap_err();
    match err {
        program::ProgramError::NotPositiveDefinite { pivot, value } => {
            assert_eq!(pivot, 4, "rows 1 and 4 share a state; the Schur complement of row 4 is negative");
            assert!(value <= 0.0);
        }
    }
    assert_eq!(mem.p, p_before, "P untouched by a failed update");
}

/// A non-positive measurement variance cannot be whitened: a clear error, not NaN words.
#[test]
fn non_positive_r_is_an_error() {
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    let plan = Ranges::calibrate(&setup, &trace, true).plan(32, Rounding::Nearest, 1).unwrap();
    let mut eng = FixedEngine::fixed(&plan, UpdateForm::Symmetric);
    eng.reset(&StateMat::identity());
    let mut c = qekf::ekf::model::MeasJac::zeros();
    c[(0, 4)] = 1.0;
    let mut r_diag = setup.filter.qz_diag;
    r_diag[2] = -1e-3;
    let before = eng.covariance();
    let e = eng.update(&Measurement { rows: 6, c, innovation: Default::default(), r_diag, gate: None }).unwrap_err();
    assert!(matches!(e, EngineError::Backend(ref m) if m.contains("R[2]")), "{e:?}");
    assert_eq!(eng.covariance(), before);
}

/// The engine reports a failed Cholesky as a typed error and the filter recovers: the step
/// keeps the predicted state, later steps update again.
#[test]
fn failed_cholesky_is_a_flagged_recoverable_step() {
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    // 14 bits: the innovation covariance is not positive definite in the working precision.
    let plan = Ranges::calibrate(&setup, &trace, true).plan(14, Rounding::Nearest, 1).unwrap();
    let mut f = Filter::new(setup, Variant::Published, LossPolicy::ReuseLast, FixedEngine::fixed(&plan, UpdateForm::Symmetric));
    let r = ekf::replay(&mut f, &trace, |_| {});
    assert!(r.stats.failures > 0);
    let failure = r.reports.iter().find_map(|s| s.failure.clone()).unwrap();
    assert!(matches!(failure, EngineError::NotPositiveDefinite { pivot, .. } if pivot < N_MEAS), "{failure:?}");
    assert!(r.rows.iter().all(|row| row.x.iter().all(|v| v.is_finite())), "a failed step never produces garbage");
}

/// Issue #3's acceptance: at 32-bit words the replay stays within 0.01 mm and 0.001 deg of f64
/// at every step, with zero saturations.
#[test]
fn replay_at_32_bits_within_0_01_mm_and_0_001_deg_of_f64() {
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    for form in [UpdateForm::Symmetric, UpdateForm::Published] {
        let cfg = SweepConfig { variant: Variant::Published, policy: LossPolicy::ReuseLast, form, rounding: Rounding::Nearest, margin_bits: 1 };
        let plan = Ranges::calibrate(&setup, &trace, true).plan(32, Rounding::Nearest, 1).unwrap();
        let (fixed, stats) = sweep::fixed_replay(&setup, &trace, &plan, &cfg);
        let mut f = Filter::new(setup.clone(), Variant::Published, LossPolicy::ReuseLast, F64Published::new(&StateMat::zeros()));
        let reference = ekf::replay(&mut f, &trace, |_| {});
        assert_eq!(stats.total_saturations(), 0, "{form:?}: {stats:?}");
        assert_eq!(stats.acc_overflows, 0);
        assert_eq!(fixed.stats.failures, 0);
        for (a, b) in fixed.rows.iter().zip(&reference.rows) {
            let (dp, da) = ekf::filter::pose_deviation(&a.x, &b.x);
            assert!(dp <= 0.01 && da <= 0.001, "{form:?} k = {}: {dp} mm, {da} deg", a.k);
        }
    }
}

/// The sweep CSV has the documented columns, and errors fall as words grow.
#[test]
fn sweep_csv_columns_and_errors_fall_with_word_length() {
    let setup = Setup::vendored().unwrap();
    let trace = Trace::vendored().unwrap();
    let cfg = SweepConfig {
        variant: Variant::Published,
        policy: LossPolicy::ReuseLast,
        form: UpdateForm::Symmetric,
        rounding: Rounding::Nearest,
        margin_bits: 1,
    };
    let ranges = Ranges::calibrate(&setup, &trace, true);
    let words = [16u32, 24, 32, 40, 48];
    let rows: Vec<_> = words.iter().map(|&w| sweep::sweep(&setup, &trace, &ranges, w..=w, &cfg, || {}).unwrap().remove(0)).collect();
    let mut buf = Vec::new();
    sweep::write_csv(&mut buf, &rows).unwrap();
    let text = String::from_utf8(buf).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap(), "word_bits,max_pos_err_mm,rms_pos_err_mm,max_att_err_deg,rms_att_err_deg,saturations,cholesky_failures,diverged,gate_rejections,out_of_envelope,runs");
    assert_eq!(lines.count(), words.len());
    assert!(rows[0].diverged, "16 bits cannot hold this filter (Cholesky fails)");
    for pair in rows[1..].windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        assert!(!a.diverged && !b.diverged);
        assert!(
            b.errors.max_pos_mm < a.errors.max_pos_mm / 10.0,
            "{} -> {} bits: {} -> {} mm",
            a.word_bits,
            b.word_bits,
            a.errors.max_pos_mm,
            b.errors.max_pos_mm
        );
        assert!(b.errors.max_att_deg < a.errors.max_att_deg / 10.0);
    }
    assert_eq!(sweep::smallest_sufficient(&rows, sweep::TARGET_MM, sweep::TARGET_DEG), Some(32));
}
