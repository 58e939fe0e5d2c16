//! The fixed-point host share (`qekf_core::host`) against the f64 one (`qekf::ekf::model`):
//! f, A, normalisation, h, C and z - h, for both gyro-row variants, at every state of the
//! vendored replay and at random realistic states.
//!
//! Both sides get the same inputs: the fixed state and pixels, and the f64 setup rebuilt from
//! the fixed constants (`K_int = I`, `R_cam = K_int R_cam` as rounded, so the f64 product is the
//! rounded one exactly). Each function is checked at the inputs the fixed one received, so
//! errors are the function's own, not carried from the previous stage.
//!
//! The bound of every quantity is the one derived in the module doc of `qekf_core::host`
//! (its section "Error bounds", evaluated below in [`lin_bounds`] and inline), plus an
//! allowance of ulp / 64 of the output format for the f64 reference's own rounding: each f64
//! quantity takes at most ~30 roundings of terms below 16 times the output format's range
//! 2^(I-1) (I = integer bits), so its error is below 30 * 2^-53 * 2^(I+3) < 2^(I-45), which is
//! below ulp / 64 = 2^(I-38) for the 32-bit formats.

use nalgebra::{Matrix3, Vector2, Vector3};
use proptest::prelude::*;
use qekf::ekf::model::{self, idx, j_mat, rot, skew, w_mat, StateVec, Variant};
use qekf::ekf::{replay, F64Published, Filter, LossPolicy};
use qekf::m3::setup_f64;
use qekf::setup::Setup;
use qekf::trace::Trace;
use qekf::{N_MEAS, N_STATE};
use qekf_core::host::{self, HostConfig, State};
use qekf_core::program::{A_STRUCTURE, H_STRUCTURE};
use qekf_core::qformat::{QFormat, Rounding};

fn half(f: QFormat) -> f64 {
    f.resolution() / 2.0
}

/// The f64 reference's allowance (module doc).
fn slack(f: QFormat) -> f64 {
    f.resolution() / 64.0
}

fn val(f: QFormat, raw: i32) -> f64 {
    f.to_f64(raw.into())
}

fn word(f: QFormat, v: f64) -> i32 {
    let (raw, saturated) = f.from_f64(v, Rounding::Nearest).unwrap();
    assert!(!saturated, "{v} does not fit {f:?}");
    raw as i32
}

fn vec3(f: QFormat, v: &[i32; 3]) -> Vector3<f64> {
    Vector3::from_fn(|i, _| val(f, v[i]))
}

fn mat3(f: QFormat, m: &[[i32; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| val(f, m[i][j]))
}

/// The vendored setup in fixed point, and the f64 setup holding exactly those constants.
struct Fixture {
    cfg: HostConfig,
    setup: Setup,
}

fn fixture() -> Fixture {
    let vendored = Setup::vendored().unwrap();
    let cfg = HostConfig::from_f64(&setup_f64(&vendored)).unwrap();
    let mut setup = vendored;
    setup.filter.ts = val(host::A, cfg.ts);
    setup.filter.gravity = vec3(host::ACCEL, &cfg.gravity);
    setup.imu.r_imu = mat3(host::QUAT, &cfg.r_imu);
    setup.imu.o_imu = vec3(host::METRE, &cfg.o_imu);
    setup.camera.k_int = Matrix3::identity();
    setup.camera.r_cam = mat3(host::KR, &cfg.k_rcam);
    setup.markers = cfg.markers.map(|m| vec3(host::METRE, &m));
    Fixture { cfg, setup }
}

fn quantise(x: &StateVec) -> State {
    std::array::from_fn(|i| word(host::state_format(i), x[i]))
}

fn real(x: &State) -> StateVec {
    StateVec::from_fn(|i, _| val(host::state_format(i), x[i]))
}

fn host_variant(v: Variant) -> host::Variant {
    match v {
        Variant::Published => host::Variant::Published,
        Variant::Corrected => host::Variant::Corrected,
    }
}

/// Records the largest error / bound ratio; fails on the first error above its bound.
#[derive(Default)]
struct Check {
    worst: f64,
}

impl Check {
    fn near(&mut self, what: &str, got: f64, want: f64, bound: f64) -> Result<(), String> {
        let err = (got - want).abs();
        if err <= bound {
            self.worst = self.worst.max(err / bound);
            Ok(())
        } else {
            Err(format!("{what}: fixed {got:e}, f64 {want:e}, error {err:e} > bound {bound:e}"))
        }
    }
}

/// The bounds of h and C at x (module doc of `qekf_core::host`, "Error bounds"), before the f64
/// allowance.
fn lin_bounds(x: &StateVec, s: &Setup, variant: Variant, markers: Option<&[Vector2<f64>; 4]>) -> ([f64; N_MEAS], [[f64; N_STATE]; N_MEAS]) {
    use host::{ACCEL, B, C_ACC, C_CAM, H_CAM, J_ACC, J_CAM, METRE, QUAT, RATE, U_ACC, W_OMEGA};
    let v3 = |at: usize| x.fixed_rows::<3>(at).into_owned();
    let q = x.fixed_rows::<4>(idx::Q).into_owned();
    let (w, wa) = (v3(idx::OMEGA), v3(idx::ALPHA));
    let (r_imu, o) = (s.imu.r_imu, s.imu.o_imu);
    let r = rot(&q);
    let r_rt = r_imu * r.transpose();
    let u = v3(idx::A) + s.filter.gravity + (skew(&w) * skew(&w) + skew(&wa)) * o;
    let wm = w_mat(&w, &o);
    let hq = half(QUAT);
    let e_rrt = |i: usize| (r_imu.row(i).abs().sum() + 1.0) * hq;
    let e_u = w.abs().sum() * half(METRE) + half(U_ACC);
    let e_j = 4.0 * q.abs().sum() * e_u + half(J_ACC);
    let e_w = half(W_OMEGA);
    let (mut hb, mut cb) = ([0.0; N_MEAS], [[0.0; N_STATE]; N_MEAS]);
    for i in 0..3 {
        let e = e_rrt(i);
        hb[i] = half(RATE);
        if variant == Variant::Published {
            cb[i][idx::OMEGA..idx::OMEGA + 3].fill(e);
        }
        hb[3 + i] = (0..3).map(|j| u[j].abs() * e + r_rt[(i, j)].abs() * e_u + e * e_u).sum::<f64>() + half(ACCEL);
        let row = &mut cb[3 + i];
        row[idx::Q..idx::Q + 4].fill(r_imu.row(i).abs().sum() * e_j + half(C_ACC));
        for j in 0..3 {
            row[idx::OMEGA + j] = (0..3).map(|k| r_rt[(i, k)].abs() * e_w + wm[(k, j)].abs() * e + e * e_w).sum::<f64>() + half(C_ACC);
            row[idx::ALPHA + j] = (o.abs().sum() - o[j].abs()) * e + half(C_ACC);
            row[idx::A + j] = e + half(C_ACC);
        }
    }
    let kr = s.camera.k_int * s.camera.r_cam;
    for (m, (px, xi)) in markers.into_iter().flatten().zip(&s.markers).enumerate() {
        let b = skew(&Vector3::new(px.x, px.y, 1.0)) * kr;
        let d = xi - v3(idx::P);
        let rtd = r.transpose() * d;
        let jd = j_mat(&q, &d);
        let (e_b, e_rtd, e_jd) = (half(B), d.abs().sum() * hq + half(METRE), half(J_CAM));
        for k in 0..2 {
            let row = host::IMU_ROWS + 2 * m + k;
            hb[row] = (0..3).map(|j| b[(k, j)].abs() * e_rtd + rtd[j].abs() * e_b + e_b * e_rtd).sum::<f64>() + half(H_CAM);
            for j in 0..4 {
                cb[row][idx::Q + j] = (0..3).map(|l| b[(k, l)].abs() * e_jd + jd[(l, j)].abs() * e_b + e_b * e_jd).sum::<f64>() + half(C_CAM);
            }
            for j in 0..3 {
                cb[row][idx::P + j] = (0..3).map(|l| b[(k, l)].abs() * hq + r[(j, l)].abs() * e_b + e_b * hq).sum::<f64>() + half(C_CAM);
            }
        }
    }
    (hb, cb)
}

/// One step's host share at the fixed state `xq`: f and A at xq, normalisation of f(xq), h, C
/// and z - h at the normalised prediction (as the filter runs them). Returns the largest
/// error / bound ratio.
fn check(fx: &Fixture, xq: &State, pixels: Option<[[i32; 2]; 4]>, z: [i32; 6], variant: Variant) -> Result<f64, String> {
    use host::{A, QUAT};
    let mut ck = Check::default();
    let herr = |e: host::HostError| format!("fixed host share failed: {e}");

    // f and A.
    let x = real(xq);
    let (fq, t) = host::predict(xq, &fx.cfg).map_err(herr)?;
    let (f_ref, a_ref) = (model::predict_state(&x, fx.setup.filter.ts), model::transition_jacobian(&x, fx.setup.filter.ts));
    let q1 = x.fixed_rows::<4>(idx::Q).abs().sum();
    for i in 0..N_STATE {
        let f = host::state_format(i);
        let bound = match i {
            0..=3 => (q1 - x[i].abs()) * half(A) + half(QUAT),
            4..=6 | 10..=15 => half(f),
            _ => 0.0,
        };
        ck.near(&format!("f[{i}]"), val(f, fq[i]), f_ref[i], bound + slack(f))?;
        for j in 0..N_STATE {
            let a = t.get(i, j);
            if a != 0 && !A_STRUCTURE[i].contains(&j) {
                return Err(format!("A[{i}][{j}] = {a} is outside A_STRUCTURE"));
            }
            let bound = if i < 4 && j < 7 && i != j { half(A) } else { 0.0 };
            ck.near(&format!("A[{i}][{j}]"), val(A, a), a_ref[(i, j)], bound + slack(A))?;
        }
    }

    // Normalisation of f(xq).
    let mut xn = fq;
    host::normalise_quaternion(&mut xn).map_err(herr)?;
    let mut n_ref = real(&fq);
    let norm = n_ref.fixed_rows::<4>(idx::Q).norm();
    model::normalise_quaternion(&mut n_ref);
    let ulp = QUAT.resolution();
    let d_r = ulp * (1.0 / (norm * (norm - ulp))).max(1.0);
    for k in 0..4 {
        let bound = real(&fq)[k].abs() * d_r + half(QUAT) + slack(QUAT);
        ck.near(&format!("q/|q| [{k}]"), val(QUAT, xn[k]), n_ref[k], bound)?;
    }
    if xn[4..] != fq[4..] {
        return Err("normalisation changed a state other than q".into());
    }

    // h, C and z - h at the normalised prediction.
    let x = real(&xn);
    let markers = pixels.map(|p| p.map(|[u, v]| Vector2::new(val(host::PIXEL, u), val(host::PIXEL, v))));
    let lin = host::linearise(&xn, &fx.cfg, host_variant(variant), pixels.as_ref()).map_err(herr)?;
    let lin_ref = model::linearise(&x, &fx.setup, variant, markers.as_ref());
    if lin.rows != lin_ref.rows {
        return Err(format!("rows {} != {}", lin.rows, lin_ref.rows));
    }
    let (hb, cb) = lin_bounds(&x, &fx.setup, variant, markers.as_ref());
    let nu = host::innovation(&lin, &z).map_err(herr)?;
    for r in 0..N_MEAS {
        let (fh, fc) = (host::meas_format(r), host::c_format(r));
        let z_r = if r < 6 { val(fh, z[r]) } else { 0.0 };
        let used = r < lin.rows;
        let (h_ref, nu_ref) = if used { (lin_ref.h[r], z_r - lin_ref.h[r]) } else { (0.0, 0.0) };
        ck.near(&format!("h[{r}]"), val(fh, lin.h[r]), h_ref, hb[r] + slack(fh))?;
        ck.near(&format!("(z - h)[{r}]"), val(fh, nu[r]), nu_ref, hb[r] + slack(fh))?;
        for (j, &c) in lin.c[r].iter().enumerate() {
            if c != 0 && !H_STRUCTURE[r].contains(&j) {
                return Err(format!("C[{r}][{j}] = {c} is outside H_STRUCTURE"));
            }
            ck.near(&format!("C[{r}][{j}]"), val(fc, c), lin_ref.c[(r, j)], cb[r][j] + slack(fc))?;
        }
    }
    Ok(ck.worst)
}

fn z_words(gyro: &Vector3<f64>, acc: &Vector3<f64>) -> [i32; 6] {
    std::array::from_fn(|r| if r < 3 { word(host::RATE, gyro[r]) } else { word(host::ACCEL, acc[r - 3]) })
}

#[test]
fn state_offsets_and_formats_match_the_model() {
    assert_eq!(
        [host::idx::Q, host::idx::OMEGA, host::idx::ALPHA, host::idx::P, host::idx::V, host::idx::A, host::idx::BG, host::idx::BA],
        [idx::Q, idx::OMEGA, idx::ALPHA, idx::P, idx::V, idx::A, idx::BG, idx::BA]
    );
    assert_eq!((host::IMU_ROWS, qekf_core::program::N_STATE, qekf_core::program::N_MEAS), (model::IMU_ROWS, N_STATE, N_MEAS));
}

/// Every constant is the setup's, rounded to nearest once (K_int R_cam: the f64 product).
#[test]
fn host_config_rounds_the_vendored_setup_to_nearest() {
    let s = Setup::vendored().unwrap();
    let fx = fixture();
    let near = |got: f64, want: f64, f: QFormat| assert!((got - want).abs() <= half(f), "{got} vs {want}");
    near(fx.setup.filter.ts, s.filter.ts, host::A);
    let kr = s.camera.k_int * s.camera.r_cam;
    for i in 0..3 {
        near(fx.setup.filter.gravity[i], s.filter.gravity[i], host::ACCEL);
        near(fx.setup.imu.o_imu[i], s.imu.o_imu[i], host::METRE);
        for j in 0..3 {
            near(fx.setup.imu.r_imu[(i, j)], s.imu.r_imu[(i, j)], host::QUAT);
            near(fx.setup.camera.r_cam[(i, j)], kr[(i, j)], host::KR);
        }
        for (m, xi) in fx.setup.markers.iter().zip(&s.markers) {
            near(m[i], xi[i], host::METRE);
        }
    }
    for (raw, v) in fx.cfg.qx_diag.iter().zip(s.filter.qx_diag.iter()).chain(fx.cfg.qz_diag.iter().zip(s.filter.qz_diag.iter())) {
        near(host::VARIANCE.to_f64(*raw), *v, host::VARIANCE);
    }
}

/// At every state of the vendored replay (f64 published engine), with the next sample's
/// inputs under the reuse-last policy, for both variants.
#[test]
fn host_share_is_within_its_bounds_on_the_vendored_replay() {
    let fx = fixture();
    let trace = Trace::vendored().unwrap();
    for variant in [Variant::Published, Variant::Corrected] {
        let setup = Setup::vendored().unwrap();
        let mut filter = Filter::new(setup, variant, LossPolicy::ReuseLast, F64Published::new(&model::StateMat::zeros()));
        let run = replay(&mut filter, &trace, |_| {});
        let (mut markers, mut imu) = (trace.samples[0].markers_complete(), trace.samples[0].imu);
        let mut worst = 0.0f64;
        let mut camera_steps = 0;
        for (row, sample) in run.rows.iter().zip(&trace.samples[1..]) {
            markers = sample.markers_complete().or(markers);
            imu = sample.imu.or(imu);
            let imu = imu.expect("the vendored trace starts with an IMU sample");
            let pixels = markers.map(|m| m.map(|p| [word(host::PIXEL, p.x), word(host::PIXEL, p.y)]));
            camera_steps += pixels.is_some() as usize;
            let ratio = check(&fx, &quantise(&row.x), pixels, z_words(&imu.gyro, &imu.acc), variant)
                .unwrap_or_else(|e| panic!("{variant:?}, state k = {}: {e}", row.k));
            worst = worst.max(ratio);
        }
        assert!(camera_steps > 0);
        eprintln!("{variant:?}: {} states, largest error / bound = {worst:.3}", run.rows.len() - 1);
    }
}

/// A realistic platform state: a unit quaternion, |omega_i|, |alpha_i| <= 1, p in the
/// working volume, |a_i| <= 3 m/s^2, small biases; markers anywhere on the 640 x 480 image.
fn realistic() -> impl Strategy<Value = (StateVec, Option<[Vector2<f64>; 4]>, [f64; 6])> {
    let v3 = |lo: f64, hi: f64| prop::array::uniform3(lo..hi);
    (
        prop::array::uniform4(-1.0..1.0f64).prop_filter("|q| > 0.3", |q| q.iter().map(|v| v * v).sum::<f64>() > 0.09),
        v3(-1.0, 1.0),
        v3(-1.0, 1.0),
        (0.2..1.2f64, 0.0..1.0f64, 0.0..1.0f64),
        v3(-0.5, 0.5),
        v3(-3.0, 3.0),
        v3(-0.2, 0.2),
        v3(-0.5, 0.5),
        prop::option::of(prop::array::uniform4((0.0..640.0f64, 0.0..480.0f64))),
        prop::array::uniform6(-4.0..4.0f64),
    )
        .prop_map(|(q, w, wa, (px, py, pz), v, a, bg, ba, pixels, z)| {
            let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            let mut x = StateVec::zeros();
            for k in 0..4 {
                x[k] = q[k] / n;
            }
            for (at, b) in [(idx::OMEGA, w), (idx::ALPHA, wa), (idx::P, [px, py, pz]), (idx::V, v), (idx::A, a), (idx::BG, bg), (idx::BA, ba)] {
                for k in 0..3 {
                    x[at + k] = b[k];
                }
            }
            let markers = pixels.map(|p| p.map(|(u, v)| Vector2::new(u, v)));
            // z: gyro in rad/s, accelerometer near gravity.
            (x, markers, [z[0], z[1], z[2], z[3], z[4], 9.81 + z[5]])
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]
    #[test]
    fn host_share_is_within_its_bounds_at_random_states((x, markers, z) in realistic(), corrected in any::<bool>()) {
        let fx = fixture();
        let variant = if corrected { Variant::Corrected } else { Variant::Published };
        let pixels = markers.map(|m| m.map(|p| [word(host::PIXEL, p.x), word(host::PIXEL, p.y)]));
        let z = z_words(&Vector3::new(z[0], z[1], z[2]), &Vector3::new(z[3], z[4], z[5]));
        if let Err(e) = check(&fx, &quantise(&x), pixels, z, variant) {
            return Err(TestCaseError::fail(e));
        }
    }
}
