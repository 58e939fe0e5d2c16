//! Stewart-platform kinematics: the joint geometry of Table 5 (eqs. 10-11 of the paper), inverse
//! kinematics (leg lengths from a pose, eqs. 34-35) and forward kinematics (the pose from six
//! leg lengths, eq. 36) by Levenberg-Marquardt warm-started from the previous pose.
//!
//! Frames. World coordinates are the filter's (`setup.toml`): metres, the markers on the base
//! plane z = 0, the camera looking down from z ~ 0.56 m. The top frame is the filter's body
//! frame: its origin is the state's p (the paper takes the camera as the origin of the local
//! coordinates) and its attitude is R(q) of [`crate::ekf::model::rot`] (body to world), so a
//! top joint sits at `p + R(q) T_i`. The base frame has the world's attitude and its origin at
//! [`DEFAULT_BASE_ORIGIN`], `(px, py, 0)` of the published setup (the centre the marker
//! positions are built from). The top joints lie in the top frame's z = 0 plane and the base
//! joints in the world's z = 0 plane.
//!
//! Eq. (34) as printed adds p to the base joints too and writes row vectors; the kinematics
//! here use the standard form it stands for: `L_i = |p + R(q) T_i - (o_B + B_i)|` (eq. 35).
//!
//! Joint angles follow eq. (11) as printed: `lambda_i = i pi/3 - phi_B/2` for odd i and
//! `lambda_i = lambda_{i-1} - phi_B` for even i (likewise psi_i with phi_T). phi_T is missing
//! from the published Table 5; the default is [`DEFAULT_PHI_TOP`] = pi/2 (= 2 pi/3 - phi_B):
//! it puts the top joints at the same six azimuths as the base joints (close pairs 30 deg apart,
//! 90 deg gaps), joined with a twist, which is well conditioned (condition number of the
//! scaled IK Jacobian ~8 at the rest pose, against ~7 at the best phi_T and infinity at the
//! singular phi_T = phi_B, where every leg lies in a vertical plane through the axis and yaw is
//! not observable from the leg lengths).

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::{Matrix3, SMatrix, SVector, Vector3, Vector4};

use crate::ekf::model::{euler_rpy, rot};
use crate::setup::PlatformSetup;

/// phi_T when the setup does not give it (see the module documentation).
pub const DEFAULT_PHI_TOP: f64 = FRAC_PI_2;

/// World position of the base frame's origin: `(px, py, 0)` of the published setup.
pub const DEFAULT_BASE_ORIGIN: [f64; 3] = [0.701, 0.4995, 0.0];

/// The rest pose of the vendored experiments (k = 0 of every `expNN_truth.csv`): position (m)
/// and roll, pitch, yaw (rad).
pub const REST_POSE: ([f64; 3], [f64; 3]) = ([0.6974231583606498, 0.4995296662965495, 0.5558090092093487], [0.00671, 0.00343, -0.01246]);

/// What can go wrong in the kinematics. No function of this module panics on bad numbers.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    #[error("{what} is not finite ({value})")]
    NotFinite { what: String, value: f64 },
    #[error("leg {leg} has length {value} m; leg lengths must be positive")]
    NonPositiveLeg { leg: usize, value: f64 },
    #[error("invalid platform geometry: {0}")]
    Geometry(String),
    #[error("the warm-start quaternion has norm {0}; it must be a (nearly) unit quaternion")]
    BadQuaternion(f64),
    #[error("forward kinematics did not converge in {iterations} iterations (rms leg residual {residual:.3e} m)")]
    NoConvergence { iterations: usize, residual: f64 },
    #[error("no pose near the warm start has these leg lengths: the best fit leaves an rms leg residual of {residual:.3e} m (tolerance {tolerance:.1e} m)")]
    Unreachable { residual: f64, tolerance: f64 },
}

/// A pose of the top: position (m, world) and attitude (unit quaternion `[eta, e]`, body to
/// world as in [`crate::ekf::model::rot`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub p: Vector3<f64>,
    pub q: Vector4<f64>,
}

impl Pose {
    /// From position and roll, pitch, yaw (rad, ZYX: R = Rz(yaw) Ry(pitch) Rx(roll), the
    /// convention of [`crate::ekf::model::euler_rpy`]).
    pub fn from_rpy(p: Vector3<f64>, rpy: Vector3<f64>) -> Pose {
        Pose { p, q: quat_from_rpy(&rpy) }
    }

    /// The rest pose of the vendored experiments ([`REST_POSE`]).
    pub fn rest() -> Pose {
        let (p, rpy) = REST_POSE;
        Pose::from_rpy(Vector3::from(p), Vector3::from(rpy))
    }

    /// Roll, pitch, yaw (rad).
    pub fn rpy(&self) -> Vector3<f64> {
        euler_rpy(&self.q)
    }

    /// R(q), body (top) to world.
    pub fn rot(&self) -> Matrix3<f64> {
        rot(&self.q)
    }

    fn check(&self, what: &str) -> Result<(), KinematicsError> {
        for (i, v) in self.p.iter().chain(self.q.iter()).enumerate() {
            if !v.is_finite() {
                let part = if i < 3 { format!("{what} position [{i}]") } else { format!("{what} quaternion [{}]", i - 3) };
                return Err(KinematicsError::NotFinite { what: part, value: *v });
            }
        }
        let n = self.q.norm();
        if (n - 1.0).abs() > 1e-6 {
            return Err(KinematicsError::BadQuaternion(n));
        }
        Ok(())
    }
}

/// Hamilton product a * b of quaternions `[eta, e]`.
pub fn quat_mul(a: &Vector4<f64>, b: &Vector4<f64>) -> Vector4<f64> {
    let (a0, av) = (a[0], Vector3::new(a[1], a[2], a[3]));
    let (b0, bv) = (b[0], Vector3::new(b[1], b[2], b[3]));
    let v = bv * a0 + av * b0 + av.cross(&bv);
    Vector4::new(a0 * b0 - av.dot(&bv), v.x, v.y, v.z)
}

/// Conjugate of a quaternion.
pub fn quat_conj(q: &Vector4<f64>) -> Vector4<f64> {
    Vector4::new(q[0], -q[1], -q[2], -q[3])
}

/// exp of a rotation vector (rad): the unit quaternion of a rotation by |v| about v.
pub fn quat_exp(v: &Vector3<f64>) -> Vector4<f64> {
    let angle = v.norm();
    let half = 0.5 * angle;
    // sin(x)/x with its Taylor series near 0.
    let s = if angle < 1e-8 { 0.5 - angle * angle / 48.0 } else { half.sin() / angle };
    Vector4::new(half.cos(), v.x * s, v.y * s, v.z * s)
}

/// The unit quaternion of roll, pitch, yaw (ZYX), the inverse of `euler_rpy` (for |pitch| <
/// pi/2).
pub fn quat_from_rpy(rpy: &Vector3<f64>) -> Vector4<f64> {
    let (sr, cr) = (0.5 * rpy.x).sin_cos();
    let (sp, cp) = (0.5 * rpy.y).sin_cos();
    let (sy, cy) = (0.5 * rpy.z).sin_cos();
    Vector4::new(cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)
}

/// Joint angles of eq. (11) as printed: `i pi/3 - phi/2` for odd i, the previous angle minus
/// phi for even i (i = 1..6; index 0 is joint 1).
pub fn joint_angles(phi: f64) -> [f64; 6] {
    let mut a = [0.0; 6];
    for i in 1..=6usize {
        a[i - 1] = if i % 2 == 1 { i as f64 * PI / 3.0 - phi / 2.0 } else { a[i - 2] - phi };
    }
    a
}

/// Joint positions of eq. (10) on a circle of radius r (in the plane z = 0 of their frame).
pub fn joint_positions(r: f64, phi: f64) -> [Vector3<f64>; 6] {
    joint_angles(phi).map(|a| Vector3::new(r * a.cos(), r * a.sin(), 0.0))
}

/// Options of the forward kinematics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FkOptions {
    pub max_iterations: usize,
    /// A solution must fit the leg lengths to this rms residual (m).
    pub residual_tol: f64,
    /// Initial damping (relative to the diagonal of J^T J).
    pub lambda0: f64,
}

impl Default for FkOptions {
    fn default() -> Self {
        FkOptions { max_iterations: 200, residual_tol: 1e-9, lambda0: 1e-3 }
    }
}

/// A forward-kinematics solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FkSolution {
    pub pose: Pose,
    pub iterations: usize,
    /// rms of L_i - L_hat_i (m).
    pub residual: f64,
}

/// The platform: geometry and joint positions.
#[derive(Debug, Clone, PartialEq)]
pub struct Platform {
    pub r_bottom: f64,
    pub r_top: f64,
    pub phi_bottom: f64,
    pub phi_top: f64,
    /// Whether phi_top is [`DEFAULT_PHI_TOP`] because the setup did not give it.
    pub phi_top_defaulted: bool,
    /// World position of the base frame origin.
    pub base_origin: Vector3<f64>,
    /// Base joints b_i in world coordinates (`base_origin + B_i`).
    pub base_joints: [Vector3<f64>; 6],
    /// Top joints T_i in the top frame.
    pub top_joints: [Vector3<f64>; 6],
}

impl Platform {
    /// A platform of the given radii (m) and joint-pair angles (rad), base at `base_origin`.
    pub fn new(r_bottom: f64, r_top: f64, phi_bottom: f64, phi_top: f64, base_origin: Vector3<f64>) -> Result<Platform, KinematicsError> {
        for (what, v) in [("r_bottom", r_bottom), ("r_top", r_top), ("phi_bottom", phi_bottom), ("phi_top", phi_top)] {
            if !v.is_finite() {
                return Err(KinematicsError::NotFinite { what: what.into(), value: v });
            }
        }
        if let Some(v) = base_origin.iter().find(|v| !v.is_finite()) {
            return Err(KinematicsError::NotFinite { what: "base origin".into(), value: *v });
        }
        if r_bottom <= 0.0 || r_top <= 0.0 {
            return Err(KinematicsError::Geometry(format!("radii must be positive (r_bottom {r_bottom}, r_top {r_top})")));
        }
        if !(0.0..2.0 * PI / 3.0).contains(&phi_bottom) || !(0.0..2.0 * PI / 3.0).contains(&phi_top) {
            return Err(KinematicsError::Geometry(format!("joint-pair angles must be in [0, 2 pi/3) (phi_bottom {phi_bottom}, phi_top {phi_top})")));
        }
        let base = joint_positions(r_bottom, phi_bottom).map(|b| b + base_origin);
        let top = joint_positions(r_top, phi_top);
        Ok(Platform { r_bottom, r_top, phi_bottom, phi_top, phi_top_defaulted: false, base_origin, base_joints: base, top_joints: top })
    }

    /// The platform of a setup (Table 5), phi_T defaulting to [`DEFAULT_PHI_TOP`], base at
    /// [`DEFAULT_BASE_ORIGIN`].
    pub fn from_setup(s: &PlatformSetup) -> Result<Platform, KinematicsError> {
        let mut p = Platform::new(s.r_bottom, s.r_top, s.phi_bottom, s.phi_top.unwrap_or(DEFAULT_PHI_TOP), Vector3::from(DEFAULT_BASE_ORIGIN))?;
        p.phi_top_defaulted = s.phi_top.is_none();
        Ok(p)
    }

    /// The vendored geometry (Table 5: r_B = 0.35 m, r_T = 0.25 m, phi_B = pi/6, phi_T
    /// defaulted).
    pub fn table5() -> Platform {
        let mut p = Platform::new(0.35, 0.25, PI / 6.0, DEFAULT_PHI_TOP, Vector3::from(DEFAULT_BASE_ORIGIN)).expect("Table 5 geometry is valid");
        p.phi_top_defaulted = true;
        p
    }

    /// Leg vectors `T_b,i - B_b,i` (world) of a pose, unchecked.
    pub fn leg_vectors(&self, pose: &Pose) -> [Vector3<f64>; 6] {
        let r = rot(&pose.q);
        std::array::from_fn(|i| pose.p + r * self.top_joints[i] - self.base_joints[i])
    }

    /// Inverse kinematics (eqs. 34-35): the six leg lengths of a pose. The quaternion must be
    /// (nearly) unit; non-finite input is rejected.
    pub fn inverse(&self, pose: &Pose) -> Result<[f64; 6], KinematicsError> {
        pose.check("pose")?;
        let q = pose.q.normalize();
        Ok(self.leg_vectors(&Pose { p: pose.p, q }).map(|l| l.norm()))
    }

    /// Forward kinematics (eq. 36) warm-started from `warm` with default options.
    pub fn forward(&self, legs: &[f64; 6], warm: &Pose) -> Result<Pose, KinematicsError> {
        self.forward_with(legs, warm, &FkOptions::default()).map(|s| s.pose)
    }

    /// Forward kinematics: minimises sum (L_i - L_hat_i(pose))^2 by Levenberg-Marquardt from
    /// `warm` (the previous pose). The attitude is updated multiplicatively,
    /// `q <- exp(delta) * q` with a world-frame rotation vector delta, so q stays unit.
    /// Returns [`KinematicsError::Unreachable`] when the iteration stalls with a residual above
    /// `residual_tol` (no pose near the warm start has these lengths) and
    /// [`KinematicsError::NoConvergence`] when it runs out of iterations.
    pub fn forward_with(&self, legs: &[f64; 6], warm: &Pose, opt: &FkOptions) -> Result<FkSolution, KinematicsError> {
        for (i, &l) in legs.iter().enumerate() {
            if !l.is_finite() {
                return Err(KinematicsError::NotFinite { what: format!("leg {} length", i + 1), value: l });
            }
            if l <= 0.0 {
                return Err(KinematicsError::NonPositiveLeg { leg: i + 1, value: l });
            }
        }
        warm.check("warm-start")?;
        let target = SVector::<f64, 6>::from_column_slice(legs);
        let mut pose = Pose { p: warm.p, q: warm.q.normalize() };
        let (mut r, mut j) = self.residual_jacobian(&pose, &target);
        let mut cost = r.norm_squared();
        let rms = |c: f64| (c / 6.0).sqrt();
        let mut lambda = opt.lambda0;
        let mut stalled = 0;
        for it in 0..opt.max_iterations {
            if rms(cost) <= opt.residual_tol * 1e-4 {
                return Ok(FkSolution { pose, iterations: it, residual: rms(cost) });
            }
            let jtj = j.transpose() * j;
            let g = j.transpose() * r;
            // First-order optimality at a non-zero residual: a local minimum, not a solution.
            let stationary = g.norm() <= 1e-12 * (1.0 + j.norm() * r.norm());
            if stationary || stalled >= 3 {
                let residual = rms(cost);
                if residual <= opt.residual_tol {
                    return Ok(FkSolution { pose, iterations: it, residual });
                }
                return Err(KinematicsError::Unreachable { residual, tolerance: opt.residual_tol });
            }
            let cost_before = cost;
            let mut accepted = false;
            // Inner loop: raise the damping until a step lowers the cost.
            while lambda < 1e12 {
                let mut a = jtj;
                for d in 0..6 {
                    a[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
                }
                let Some(step) = a.cholesky().map(|c| c.solve(&(-g))) else {
                    lambda *= 10.0;
                    continue;
                };
                let trial =
                    Pose { p: pose.p + step.fixed_rows::<3>(0), q: quat_mul(&quat_exp(&step.fixed_rows::<3>(3).into_owned()), &pose.q).normalize() };
                let (rt, jt) = self.residual_jacobian(&trial, &target);
                let ct = rt.norm_squared();
                if ct.is_finite() && ct < cost {
                    pose = trial;
                    r = rt;
                    j = jt;
                    cost = ct;
                    lambda = (lambda / 10.0).max(1e-15);
                    accepted = true;
                    break;
                }
                lambda *= 10.0;
            }
            // Progress too small to matter: after a few such steps, call it a minimum.
            if accepted && cost_before - cost <= 1e-10 * cost_before {
                stalled += 1;
            } else {
                stalled = 0;
            }
            if !accepted {
                // No step lowers the cost: a (local) minimum.
                let residual = rms(cost);
                if residual <= opt.residual_tol {
                    return Ok(FkSolution { pose, iterations: it, residual });
                }
                return Err(KinematicsError::Unreachable { residual, tolerance: opt.residual_tol });
            }
        }
        let residual = rms(cost);
        if residual <= opt.residual_tol {
            return Ok(FkSolution { pose, iterations: opt.max_iterations, residual });
        }
        Err(KinematicsError::NoConvergence { iterations: opt.max_iterations, residual })
    }

    /// Forward kinematics along a trajectory of leg lengths, each solve warm-started from the
    /// previous solution (the first from `start`). The error names the failing sample.
    pub fn forward_trajectory(&self, legs: &[[f64; 6]], start: &Pose) -> Result<Vec<Pose>, (usize, KinematicsError)> {
        let mut out = Vec::with_capacity(legs.len());
        let mut warm = *start;
        for (n, l) in legs.iter().enumerate() {
            let pose = self.forward(l, &warm).map_err(|e| (n, e))?;
            out.push(pose);
            warm = pose;
        }
        Ok(out)
    }

    /// Residual L_hat - L and its Jacobian with respect to [dp, delta] (world-frame rotation
    /// vector): row i = [n_i^T, (R T_i x n_i)^T], n_i the unit leg vector.
    fn residual_jacobian(&self, pose: &Pose, target: &SVector<f64, 6>) -> (SVector<f64, 6>, SMatrix<f64, 6, 6>) {
        let r = rot(&pose.q);
        let mut res = SVector::<f64, 6>::zeros();
        let mut jac = SMatrix::<f64, 6, 6>::zeros();
        for i in 0..6 {
            let rt = r * self.top_joints[i];
            let l = pose.p + rt - self.base_joints[i];
            let len = l.norm();
            res[i] = len - target[i];
            let n = if len > 0.0 { l / len } else { Vector3::zeros() };
            let m = rt.cross(&n);
            for c in 0..3 {
                jac[(i, c)] = n[c];
                jac[(i, 3 + c)] = m[c];
            }
        }
        (res, jac)
    }

    /// The IK Jacobian at a pose, rotation columns scaled by r_top (so all columns are in
    /// metres of leg per metre of motion): its condition number measures how well the leg
    /// lengths determine the pose.
    pub fn condition_number(&self, pose: &Pose) -> f64 {
        let (_, mut j) = self.residual_jacobian(pose, &SVector::zeros());
        for i in 0..6 {
            for c in 3..6 {
                j[(i, c)] /= self.r_top;
            }
        }
        let sv = j.singular_values();
        sv.max() / sv.min()
    }
}
