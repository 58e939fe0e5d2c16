//! The filter's models: state transition f and its Jacobian A, measurement h and its Jacobian C
//! (`ALGORITHM.md`, steps 1-4 and 7-10). This is the "host share" of a step: a few hundred
//! flops, everything but the covariance algebra.

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Matrix4x3, SMatrix, SVector, Vector3, Vector4};

use crate::setup::Setup;
use crate::{N_MEAS, N_STATE};

pub type StateVec = SVector<f64, N_STATE>;
pub type StateMat = SMatrix<f64, N_STATE, N_STATE>;
pub type MeasVec = SVector<f64, N_MEAS>;
pub type MeasJac = SMatrix<f64, N_MEAS, N_STATE>;

/// Offsets of the state blocks (`setup.toml` header).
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

/// Rows of the IMU part of a measurement (gyro 3 + accelerometer 3).
pub const IMU_ROWS: usize = 6;

/// Which Jacobian of the gyro rows the filter uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Variant {
    /// What the published C code computes: d h_gyro / d omega = R_imu R(q)^T.
    Published,
    /// The true derivative: d h_gyro / d omega = R_imu.
    Corrected,
}

/// Skew matrix S(v) of eq. (3): S(v) u = v x u.
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// R(q) of eq. (2), built element-wise as the published code does.
pub fn rot(q: &Vector4<f64>) -> Matrix3<f64> {
    let (n, a, b, c) = (q[0], q[1], q[2], q[3]);
    Matrix3::new(
        n * n + a * a - b * b - c * c,
        2.0 * (a * b - n * c),
        2.0 * (a * c + n * b),
        2.0 * (a * b + n * c),
        n * n - a * a + b * b - c * c,
        2.0 * (b * c - n * a),
        2.0 * (a * c - n * b),
        2.0 * (b * c + n * a),
        n * n - a * a - b * b + c * c,
    )
}

/// W(y, u) = y u^T - 2 u y^T + (y^T u) I (eq. 33).
pub fn w_mat(y: &Vector3<f64>, u: &Vector3<f64>) -> Matrix3<f64> {
    y * u.transpose() - 2.0 * u * y.transpose() + Matrix3::identity() * y.dot(u)
}

/// J(q, u) = 2 [ -S(e) u , eta S(u) + W(e, u) ] (eq. 32): the derivative of R(q)^T u with
/// respect to q on unit quaternions.
pub fn j_mat(q: &Vector4<f64>, u: &Vector3<f64>) -> Matrix3x4<f64> {
    let eta = q[0];
    let e = Vector3::new(q[1], q[2], q[3]);
    let mut j = Matrix3x4::zeros();
    j.fixed_view_mut::<3, 1>(0, 0).copy_from(&(-2.0 * skew(&e) * u));
    j.fixed_view_mut::<3, 3>(0, 1).copy_from(&(2.0 * (eta * skew(u) + w_mat(&e, u))));
    j
}

fn quat(x: &StateVec) -> Vector4<f64> {
    x.fixed_rows::<4>(idx::Q).into_owned()
}

fn v3(x: &StateVec, at: usize) -> Vector3<f64> {
    x.fixed_rows::<3>(at).into_owned()
}

/// Fw = 0.5 [[0, -w^T], [w, -S(w)]] (eq. 18).
fn f_omega(w: &Vector3<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::zeros();
    m.fixed_view_mut::<1, 3>(0, 1).copy_from(&(-w.transpose()));
    m.fixed_view_mut::<3, 1>(1, 0).copy_from(w);
    m.fixed_view_mut::<3, 3>(1, 1).copy_from(&(-skew(w)));
    m * 0.5
}

/// Gq = 0.5 [[-e^T], [eta I + S(e)]] (eq. 21).
fn g_q(q: &Vector4<f64>) -> Matrix4x3<f64> {
    let e = Vector3::new(q[1], q[2], q[3]);
    let mut m = Matrix4x3::zeros();
    m.fixed_view_mut::<1, 3>(0, 0).copy_from(&(-e.transpose()));
    m.fixed_view_mut::<3, 3>(1, 0).copy_from(&(Matrix3::identity() * q[0] + skew(&e)));
    m * 0.5
}

/// The state transition x_{k+1} = f(x_k) of eq. (17) (before normalising q).
pub fn predict_state(x: &StateVec, ts: f64) -> StateVec {
    let q = quat(x);
    let w = v3(x, idx::OMEGA);
    let mut out = *x;
    let dq = f_omega(&w) * q * ts;
    for i in 0..4 {
        out[idx::Q + i] += dq[i];
    }
    for i in 0..3 {
        out[idx::OMEGA + i] += ts * x[idx::ALPHA + i];
        out[idx::P + i] += ts * x[idx::V + i];
        out[idx::V + i] += ts * x[idx::A + i];
    }
    out
}

/// A = I + Ts Ac (eqs. 19-20): the Jacobian of [`predict_state`].
pub fn transition_jacobian(x: &StateVec, ts: f64) -> StateMat {
    let q = quat(x);
    let w = v3(x, idx::OMEGA);
    let mut ac = StateMat::zeros();
    ac.fixed_view_mut::<4, 4>(idx::Q, idx::Q).copy_from(&f_omega(&w));
    ac.fixed_view_mut::<4, 3>(idx::Q, idx::OMEGA).copy_from(&g_q(&q));
    for (r, c) in [(idx::OMEGA, idx::ALPHA), (idx::P, idx::V), (idx::V, idx::A)] {
        ac.fixed_view_mut::<3, 3>(r, c).copy_from(&Matrix3::identity());
    }
    StateMat::identity() + ac * ts
}

/// Normalises the quaternion block of x in place.
pub fn normalise_quaternion(x: &mut StateVec) {
    let n = x.fixed_rows::<4>(idx::Q).norm();
    if n > 0.0 && n.is_finite() {
        x.fixed_rows_mut::<4>(idx::Q).unscale_mut(n);
    }
}

/// Predicted measurement and its Jacobian, over the first `rows` rows (6: IMU only, 14: with
/// the camera; the unused rows are zero).
#[derive(Debug, Clone)]
pub struct Linearisation {
    pub rows: usize,
    pub h: MeasVec,
    pub c: MeasJac,
}

/// h(x) and C = dh/dx (`ALGORITHM.md`, steps 7-10). `markers` are the pixel coordinates used to
/// build the camera rows; `None` gives the 6 IMU rows only.
pub fn linearise(x: &StateVec, setup: &Setup, variant: Variant, markers: Option<&[nalgebra::Vector2<f64>; 4]>) -> Linearisation {
    let q = quat(x);
    let w = v3(x, idx::OMEGA);
    let wa = v3(x, idx::ALPHA);
    let a = v3(x, idx::A);
    let bg = v3(x, idx::BG);
    let ba = v3(x, idx::BA);
    let r_imu = setup.imu.r_imu;
    let o_imu = setup.imu.o_imu;

    let rt = rot(&q).transpose();
    let ag = a + setup.filter.gravity;
    let hc = skew(&w) * skew(&w) + skew(&wa);
    let u_acc = ag + hc * o_imu;
    let r_rt = r_imu * rt;

    let mut h = MeasVec::zeros();
    let mut c = MeasJac::zeros();
    h.fixed_rows_mut::<3>(0).copy_from(&(r_imu * w + bg));
    h.fixed_rows_mut::<3>(3).copy_from(&(r_rt * u_acc + ba));

    let gyro_dw = match variant {
        Variant::Published => r_rt,
        Variant::Corrected => r_imu,
    };
    c.fixed_view_mut::<3, 3>(0, idx::OMEGA).copy_from(&gyro_dw);
    c.fixed_view_mut::<3, 3>(0, idx::BG).copy_from(&Matrix3::identity());
    c.fixed_view_mut::<3, 4>(3, idx::Q).copy_from(&(r_imu * j_mat(&q, &u_acc)));
    c.fixed_view_mut::<3, 3>(3, idx::OMEGA).copy_from(&(r_rt * w_mat(&w, &o_imu)));
    c.fixed_view_mut::<3, 3>(3, idx::ALPHA).copy_from(&(-r_rt * skew(&o_imu)));
    c.fixed_view_mut::<3, 3>(3, idx::A).copy_from(&r_rt);
    c.fixed_view_mut::<3, 3>(3, idx::BA).copy_from(&Matrix3::identity());

    let Some(markers) = markers else {
        return Linearisation { rows: IMU_ROWS, h, c };
    };
    let p = v3(x, idx::P);
    let k_rcam = setup.camera.k_int * setup.camera.r_cam;
    for (i, (m, xi)) in markers.iter().zip(setup.markers.iter()).enumerate() {
        let b = skew(&Vector3::new(m.x, m.y, 1.0)) * k_rcam;
        let d = xi - p;
        let row = IMU_ROWS + 2 * i;
        let hi = b * rt * d;
        h[row] = hi[0];
        h[row + 1] = hi[1];
        let dq = b * j_mat(&q, &d);
        let dp = -b * rt;
        c.fixed_view_mut::<2, 4>(row, idx::Q).copy_from(&dq.fixed_rows::<2>(0));
        c.fixed_view_mut::<2, 3>(row, idx::P).copy_from(&dp.fixed_rows::<2>(0));
    }
    Linearisation { rows: N_MEAS, h, c }
}

/// Roll, pitch, yaw (rad, ZYX convention) of a unit quaternion.
pub fn euler_rpy(q: &Vector4<f64>) -> Vector3<f64> {
    let (n, a, b, c) = (q[0], q[1], q[2], q[3]);
    let roll = (2.0 * (n * a + b * c)).atan2(1.0 - 2.0 * (a * a + b * b));
    let pitch = (2.0 * (n * b - c * a)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (n * c + a * b)).atan2(1.0 - 2.0 * (b * b + c * c));
    Vector3::new(roll, pitch, yaw)
}
