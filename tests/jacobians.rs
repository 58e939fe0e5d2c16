//! The analytic Jacobians against central finite differences of f and h, at random states, so
//! the derivative code is checked independently of the published reference.
//!
//! The measurement function is defined on unit quaternions, so the quaternion columns of C are
//! compared in the three tangent directions of the unit sphere at q (a radial perturbation leaves
//! the rotation unchanged and its derivative depends only on how R(q) is extended off the sphere).

use nalgebra::{SMatrix, Vector2, Vector4};
use proptest::prelude::*;
use qekf::ekf::model::{self, idx, StateVec, Variant};
use qekf::setup::Setup;

const EPS: f64 = 1e-6;

fn state_strategy() -> impl Strategy<Value = StateVec> {
    let q = prop::array::uniform4(-1.0f64..1.0).prop_filter("non-degenerate quaternion", |q| q.iter().map(|v| v * v).sum::<f64>() > 0.1);
    let rest = prop::collection::vec(-1.0f64..1.0, 21);
    (q, rest).prop_map(|(q, rest)| {
        let mut x = StateVec::zeros();
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        for i in 0..4 {
            x[i] = q[i] / n;
        }
        for (i, v) in rest.iter().enumerate() {
            x[4 + i] = *v;
        }
        // positions near the platform's working point, so the markers are in front of the camera
        x[idx::P] = 0.7 + 0.05 * x[idx::P];
        x[idx::P + 1] = 0.5 + 0.05 * x[idx::P + 1];
        x[idx::P + 2] = 0.55 + 0.05 * x[idx::P + 2];
        x
    })
}

fn markers_strategy() -> impl Strategy<Value = [Vector2<f64>; 4]> {
    prop::array::uniform4((0.0f64..640.0, 0.0f64..480.0)).prop_map(|m| m.map(|(u, v)| Vector2::new(u, v)))
}

/// Tangent basis (3 orthonormal vectors perpendicular to q).
fn tangent_basis(q: &Vector4<f64>) -> [Vector4<f64>; 3] {
    let mut basis: Vec<Vector4<f64>> = Vec::new();
    for e in 0..4 {
        let mut v = Vector4::zeros();
        v[e] = 1.0;
        v -= q * q.dot(&v);
        for b in &basis {
            v -= b * b.dot(&v);
        }
        if v.norm() > 1e-3 {
            basis.push(v.normalize());
        }
        if basis.len() == 3 {
            break;
        }
    }
    [basis[0], basis[1], basis[2]]
}

/// Compares a Jacobian column-block against central differences: |analytic - fd| must be below
/// `rel` times the largest entry of the row plus FD's own truncation/rounding floor.
fn assert_close(what: &str, row: usize, col: &str, analytic: f64, fd: f64, row_scale: f64) -> Result<(), TestCaseError> {
    let bound = 1e-6 * row_scale.max(1.0);
    prop_assert!((analytic - fd).abs() <= bound, "{what} row {row}, {col}: analytic {analytic:e}, finite difference {fd:e} (bound {bound:e})");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn measurement_jacobian_of_corrected_variant_matches_finite_differences(x in state_strategy(), m in markers_strategy()) {
        let setup = Setup::vendored().unwrap();
        let lin = model::linearise(&x, &setup, Variant::Corrected, Some(&m));
        prop_assert_eq!(lin.rows, 14);
        let h = |x: &StateVec| model::linearise(x, &setup, Variant::Corrected, Some(&m)).h;
        for r in 0..14 {
            let scale = lin.c.row(r).abs().max();
            // Non-quaternion states: plain central differences.
            for j in 4..25 {
                let (mut xp, mut xm) = (x, x);
                xp[j] += EPS;
                xm[j] -= EPS;
                let fd = (h(&xp)[r] - h(&xm)[r]) / (2.0 * EPS);
                assert_close("C", r, &format!("x{j}"), lin.c[(r, j)], fd, scale)?;
            }
            // Quaternion: tangent directions.
            let q = x.fixed_rows::<4>(0).into_owned();
            for (t_i, t) in tangent_basis(&q).iter().enumerate() {
                let (mut xp, mut xm) = (x, x);
                for i in 0..4 {
                    xp[i] += EPS * t[i];
                    xm[i] -= EPS * t[i];
                }
                let fd = (h(&xp)[r] - h(&xm)[r]) / (2.0 * EPS);
                let analytic = (lin.c.fixed_view::<1, 4>(r, 0) * t)[0];
                assert_close("C", r, &format!("q tangent {t_i}"), analytic, fd, scale)?;
            }
        }
    }

    #[test]
    fn transition_jacobian_matches_finite_differences(x in state_strategy(), ts in 0.001f64..2.0) {
        let a = model::transition_jacobian(&x, ts);
        for j in 0..25 {
            let (mut xp, mut xm) = (x, x);
            xp[j] += EPS;
            xm[j] -= EPS;
            let fd = (model::predict_state(&xp, ts) - model::predict_state(&xm, ts)) / (2.0 * EPS);
            for r in 0..25 {
                assert_close("A", r, &format!("x{j}"), a[(r, j)], fd[r], 1.0)?;
            }
        }
    }
}

/// The published gyro rows are not the derivative of h: the test above would catch them.
#[test]
fn published_gyro_rows_are_not_the_derivative() {
    let setup = Setup::vendored().unwrap();
    let mut x = setup.filter.x0;
    // a clearly non-identity attitude
    let q = Vector4::new(0.9, 0.3, -0.2, 0.25).normalize();
    x.fixed_rows_mut::<4>(0).copy_from(&q);
    let c_pub = model::linearise(&x, &setup, Variant::Published, None).c;
    let c_cor = model::linearise(&x, &setup, Variant::Corrected, None).c;
    let d_pub: SMatrix<f64, 3, 3> = c_pub.fixed_view::<3, 3>(0, idx::OMEGA).into_owned();
    let d_cor: SMatrix<f64, 3, 3> = c_cor.fixed_view::<3, 3>(0, idx::OMEGA).into_owned();
    assert!((d_cor - setup.imu.r_imu).abs().max() == 0.0);
    assert!((d_pub - d_cor).abs().max() > 0.1, "published and corrected gyro rows should differ at this attitude");
}
