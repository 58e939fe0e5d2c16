//! Tests of the integer kernels of `qekf_core::host` against exact `i128` references (bit for
//! bit) and their documented bounds. The comparison with the f64 host share is in the root
//! crate (`tests/host_share.rs`).

use proptest::prelude::*;
use qekf_core::host::{self, HostConfig, HostError, Linearisation, SetupF64, State, Sum, Variant};
use qekf_core::qformat::{requantize, Overflow, QFormat, Rounding};

/// The exact value `v * 2^-frac` rounded to nearest into `to`, or `None` if it does not fit.
fn round(v: i128, frac: i32, to: QFormat) -> Option<i32> {
    let (raw, out) = requantize(v, frac, to, Rounding::Nearest, Overflow::Saturate);
    (!out).then_some(raw as i32)
}

fn fmt32(frac: i32) -> QFormat {
    QFormat::new(32, frac).unwrap()
}

/// An i32 with a log-uniform magnitude.
fn word() -> impl Strategy<Value = i32> {
    (any::<i32>(), 0..32u32).prop_map(|(v, sh)| v >> sh)
}

/// A setup like the vendored one (`data/stewart/setup.toml`, rounded).
fn setup() -> SetupF64 {
    SetupF64 {
        ts: 1.2,
        gravity: [0.0, 0.0, 9.81],
        r_imu: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        o_imu: [0.698, 0.499, 0.556],
        k_int: [[812.5, 0.0, 322.4], [0.0, 816.0, 239.4], [0.0, 0.0, 1.0]],
        r_cam: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
        markers: [[0.801, 0.4995, 0.0], [0.701, 0.3995, 0.0], [0.601, 0.4995, 0.0], [0.701, 0.5995, 0.1]],
        qx_diag: [1e-5; 25],
        qz_diag: [1e-3; 14],
    }
}

fn config() -> HostConfig {
    HostConfig::from_f64(&setup()).unwrap()
}

/// One term of a sum: c = sign * 2^k times a * b at fa + fb fraction bits.
type Term = (bool, u32, i32, i32, i32, i32);

fn term() -> impl Strategy<Value = Term> {
    (any::<bool>(), 0..3u32, word(), word(), 20..32i32, 20..32i32)
}

proptest! {
    /// `Sum` is the exact sum while every partial sum fits an i64 (else it reports the
    /// overflow), and `round` is qformat's requantize of it, Nearest.
    #[test]
    fn sum_is_exact_then_rounds_once(terms in prop::collection::vec(term(), 1..8), to_frac in -10..70i32) {
        let frac = terms.iter().map(|t| t.4 + t.5).max().unwrap();
        let (mut sum, mut exact, mut fits) = (Sum::at(frac), 0i128, true);
        for &(neg, k, a, b, fa, fb) in &terms {
            let c = if neg { -(1 << k) } else { 1 << k };
            sum = sum.mac(c, a, fa, b, fb);
            let t = (i128::from(c) * i128::from(a) * i128::from(b)) << (frac - fa - fb);
            exact += t;
            fits &= i64::try_from(t).is_ok() && i64::try_from(exact).is_ok();
        }
        prop_assert_eq!(sum.frac(), frac);
        prop_assert_eq!(sum.value(), fits.then_some(exact as i64));
        let to = fmt32(to_frac);
        let want = if fits { round(exact, frac, to).ok_or(HostError::Range("x")) } else { Err(HostError::Range("x")) };
        prop_assert_eq!(sum.round(to, "x"), want);
    }

    /// R(q) is the exact quadratic form of eq. (2), rounded once per entry (|q| may exceed 1:
    /// an entry that does not fit is a named error).
    #[test]
    fn rot_is_the_exact_quadratic_form_rounded_once(q in prop::array::uniform4(-(1i32 << 30)..=(1 << 30)), sh in 0..3u32) {
        let q = q.map(|v| v >> sh);
        let [n, a, b, c] = q.map(i128::from);
        let exact = [
            [n * n + a * a - b * b - c * c, 2 * (a * b - n * c), 2 * (a * c + n * b)],
            [2 * (a * b + n * c), n * n - a * a + b * b - c * c, 2 * (b * c - n * a)],
            [2 * (a * c - n * b), 2 * (b * c + n * a), n * n - a * a - b * b + c * c],
        ];
        let want = exact.map(|row| row.map(|v| round(v, 60, host::QUAT)));
        if want.iter().flatten().all(Option::is_some) {
            prop_assert_eq!(host::rot(&q), Ok(want.map(|row| row.map(Option::unwrap))));
        } else {
            prop_assert_eq!(host::rot(&q), Err(HostError::Range("R(q)")));
        }
    }

    /// J(q, u) is the exact bilinear form of eq. (32), rounded once per entry; an entry that
    /// does not fit is a named error.
    #[test]
    fn j_mat_is_the_exact_bilinear_form_rounded_once(
        q in prop::array::uniform4(-(1i32 << 30)..=(1 << 30)),
        u in prop::array::uniform3(word().prop_map(|v| v >> 2)),
        out_int in 1..8i32,
    ) {
        let (qi, ui) = (q.map(i128::from), u.map(i128::from));
        let (eta, e) = (qi[0], [qi[1], qi[2], qi[3]]);
        let skew = |v: [i128; 3]| [[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]];
        let (se, su) = (skew(e), skew(ui));
        let eu: i128 = (0..3).map(|k| e[k] * ui[k]).sum();
        let mut want = [[0i128; 4]; 3];
        for i in 0..3 {
            want[i][0] = -2 * (0..3).map(|k| se[i][k] * ui[k]).sum::<i128>();
            for j in 0..3 {
                let w = e[i] * ui[j] - 2 * ui[i] * e[j] + if i == j { eu } else { 0 };
                want[i][1 + j] = 2 * (eta * su[i][j] + w);
            }
        }
        let out = fmt32(32 - out_int);
        let want: Option<Vec<[i32; 4]>> = want.iter().map(|row| {
            let r: Option<Vec<i32>> = row.iter().map(|&v| round(v, 30 + 28, out)).collect();
            r.map(|r| [r[0], r[1], r[2], r[3]])
        }).collect();
        let got = host::j_mat(&q, &u, 28, out);
        match want {
            Some(w) => prop_assert_eq!(got, Ok([w[0], w[1], w[2]])),
            None => prop_assert_eq!(got, Err(HostError::Range("J(q, u)"))),
        }
    }

    /// q / |q| within |q_k| d_r + ulp / 2 (module doc), d_r = ulp max(1, 1 / (|q| (|q| - ulp)));
    /// the f64 reference is allowed ulp / 64. Other states are untouched.
    #[test]
    fn normalise_is_within_its_bound(dir in prop::array::uniform4(-1.0..1.0f64), norm in 0.55..1.9f64, rest in word()) {
        let len = dir.iter().map(|v| v * v).sum::<f64>().sqrt();
        prop_assume!(len > 0.1);
        let mut x: State = [rest; 25];
        for k in 0..4 {
            x[k] = host::QUAT.from_f64(dir[k] / len * norm, Rounding::Nearest).unwrap().0 as i32;
        }
        let q: Vec<f64> = (0..4).map(|k| host::QUAT.to_f64(x[k].into())).collect();
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let before = x;
        host::normalise_quaternion(&mut x).unwrap();
        let ulp = host::QUAT.resolution();
        let d_r = ulp * (1.0 / (n * (n - ulp))).max(1.0);
        for k in 0..4 {
            let err = (host::QUAT.to_f64(x[k].into()) - q[k] / n).abs();
            prop_assert!(err <= q[k].abs() * d_r + ulp / 2.0 + ulp / 64.0, "q[{}]: error {:e}", k, err);
        }
        prop_assert_eq!(&x[4..], &before[4..]);
    }

    /// f and the state-dependent rows of A: each word one rounding of its exact value.
    #[test]
    fn predict_rounds_each_word_once(x in prop::array::uniform25(-(1i32 << 26)..(1 << 26)), ts in 1..i32::MAX) {
        let cfg = HostConfig { ts, ..config() };
        let (f, a) = host::predict(&x, &cfg).unwrap();
        let fa = host::A.frac_bits;
        // Ts v / 2 with its sign at every position of [I + Ts Fw | Ts Gq].
        let (q, w) = ([0, 1, 2, 3], [4, 5, 6]);
        let layout: [[(i32, usize); 7]; 4] = [
            [(0, 0), (-1, w[0]), (-1, w[1]), (-1, w[2]), (-1, q[1]), (-1, q[2]), (-1, q[3])],
            [(1, w[0]), (0, 0), (1, w[2]), (-1, w[1]), (1, q[0]), (-1, q[3]), (1, q[2])],
            [(1, w[1]), (-1, w[2]), (0, 0), (1, w[0]), (1, q[3]), (1, q[0]), (-1, q[1])],
            [(1, w[2]), (1, w[1]), (-1, w[0]), (0, 0), (-1, q[2]), (1, q[1]), (1, q[0])],
        ];
        for (i, row) in layout.iter().enumerate() {
            for (j, &(sign, k)) in row.iter().enumerate() {
                let want = if sign == 0 {
                    1 << fa
                } else {
                    let fk = host::state_format(k).frac_bits;
                    round(i128::from(sign) * i128::from(ts) * i128::from(x[k]), fa + 1 + fk, host::A).unwrap()
                };
                prop_assert_eq!(a.get(i, j), want, "A[{}][{}]", i, j);
            }
            let exact: i128 = (0..4).map(|k| i128::from(a.get(i, k)) * i128::from(x[k])).sum();
            prop_assert_eq!(f[i], round(exact, fa + 30, host::QUAT).unwrap());
        }
        for i in 4..25 {
            for j in 0..25 {
                let want = if i == j { 1 << fa } else if j == i + 3 && matches!(i, 4..=6 | 10..=15) { ts } else { 0 };
                prop_assert_eq!(a.get(i, j), want, "A[{}][{}]", i, j);
            }
            let want = if matches!(i, 4..=6 | 10..=15) {
                let (fi, fj) = (host::state_format(i).frac_bits, host::state_format(i + 3).frac_bits);
                let exact = (i128::from(x[i]) << (fa + fj - fi)) + i128::from(ts) * i128::from(x[i + 3]);
                round(exact, fa + fj, host::state_format(i)).unwrap()
            } else {
                x[i]
            };
            prop_assert_eq!(f[i], want, "f[{}]", i);
        }
    }

    /// z - h is exact in the row's format, -h on camera rows, 0 beyond `rows`; a difference
    /// that does not fit is an error, never a wrap.
    #[test]
    fn innovation_is_exact_or_an_error(h in prop::array::uniform14(any::<i32>()), z in prop::array::uniform6(any::<i32>()), camera in any::<bool>()) {
        let rows = if camera { 14 } else { 6 };
        let lin = Linearisation { rows, h, c: [[0; 25]; 14] };
        let want: Option<Vec<i32>> = (0..14).map(|r| {
            let d = if r >= rows { 0 } else { i64::from(z.get(r).copied().unwrap_or(0)) - i64::from(h[r]) };
            i32::try_from(d).ok()
        }).collect();
        match want {
            Some(w) => prop_assert_eq!(host::innovation(&lin, &z).map(|v| v.to_vec()), Ok(w)),
            None => prop_assert_eq!(host::innovation(&lin, &z), Err(HostError::Range("z - h"))),
        }
    }
}

/// Norms outside [0.5, 2) are named errors and leave the state unchanged.
#[test]
fn normalise_rejects_degenerate_quaternions() {
    let one = 1 << 30;
    for (q, what) in [([0, 0, 0, 0], "1 / |q|"), ([one / 4, one / 4, 0, 0], "1 / |q|"), ([one + one / 2, one + one / 2, 0, 0], "|q|")] {
        let mut x: State = [7; 25];
        x[..4].copy_from_slice(&q);
        let before = x;
        assert_eq!(host::normalise_quaternion(&mut x), Err(HostError::Range(what)));
        assert_eq!(x, before);
    }
}

/// Constants round to nearest; what does not fit, is not finite or is out of its domain is
/// a named error.
#[test]
fn from_f64_rounds_to_nearest_and_rejects_what_does_not_fit() {
    let s = setup();
    let cfg = config();
    let near = |raw: i64, v: f64, f: QFormat| assert!((f.to_f64(raw) - v).abs() <= f.resolution() / 2.0);
    near(cfg.ts.into(), s.ts, host::A);
    near(cfg.o_imu[0].into(), s.o_imu[0], host::METRE);
    near(cfg.k_rcam[0][2].into(), -322.4, host::KR);
    near(cfg.qz_diag[13], 1e-3, host::VARIANCE);
    let bad = [
        (SetupF64 { ts: 0.0, ..s }, "ts"),
        (SetupF64 { ts: 4.0, ..s }, "ts"),
        (SetupF64 { gravity: [0.0, f64::NAN, 9.81], ..s }, "gravity"),
        (SetupF64 { o_imu: [8.0, 0.0, 0.0], ..s }, "o_imu"),
        (SetupF64 { k_int: [[3000.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], ..s }, "k_int r_cam"),
        (SetupF64 { qx_diag: [-1e-5; 25], ..s }, "qx_diag"),
        (SetupF64 { qz_diag: [2.0; 14], ..s }, "qz_diag"),
    ];
    for (setup, what) in bad {
        assert_eq!(HostConfig::from_f64(&setup), Err(HostError::Config(what)));
    }
}

/// A value that leaves its format during linearisation is a named error.
#[test]
fn linearise_reports_range_errors_by_name() {
    let cfg = config();
    let mut x: State = [0; 25];
    x[0] = 1 << 30;
    let pixels = [[320 << 20, 240 << 20]; 4];
    assert!(host::linearise(&x, &cfg, Variant::Published, Some(&pixels)).is_ok());
    x[host::idx::P] = i32::MIN; // p = -8 m: xi - p > 8 m
    assert_eq!(host::linearise(&x, &cfg, Variant::Published, Some(&pixels)), Err(HostError::Range("xi - p")));
    assert!(host::linearise(&x, &cfg, Variant::Corrected, None).is_ok());
}
