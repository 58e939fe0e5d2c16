//! Platform kinematics: IK and FK are inverses, unreachable or bad leg lengths give errors.

use nalgebra::Vector3;
use proptest::prelude::*;

use qekf::platform::{joint_angles, FkOptions, KinematicsError, Platform, Pose, DEFAULT_PHI_TOP};
use qekf::setup::Setup;

fn platform() -> Platform {
    Platform::from_setup(&Setup::vendored().unwrap().platform).unwrap()
}

/// Largest difference between two poses: position (m) and attitude (rotation angle, rad).
fn pose_diff(a: &Pose, b: &Pose) -> (f64, f64) {
    let dp = (a.p - b.p).norm();
    let dq = (a.rot().transpose() * b.rot() - nalgebra::Matrix3::identity()).abs().max();
    (dp, dq)
}

#[test]
fn vendored_setup_has_table5_geometry_and_default_phi_top() {
    let p = platform();
    assert_eq!((p.r_bottom, p.r_top), (0.35, 0.25));
    assert!((p.phi_bottom - std::f64::consts::PI / 6.0).abs() < 1e-15);
    assert!(p.phi_top_defaulted, "setup.toml has no phi_top; the default must be used");
    assert_eq!(p.phi_top, DEFAULT_PHI_TOP);
    assert_eq!(p, Platform::table5());
    for (b, t) in p.base_joints.iter().zip(&p.top_joints) {
        assert!(((b - p.base_origin).norm() - 0.35).abs() < 1e-15);
        assert!((t.norm() - 0.25).abs() < 1e-15);
        assert_eq!(t.z, 0.0);
    }
}

#[test]
fn joint_angles_follow_eq_11() {
    // phi_B = pi/6: odd joints at i pi/3 - pi/12, even ones pi/6 before the previous one.
    let deg = joint_angles(std::f64::consts::PI / 6.0).map(f64::to_degrees);
    let want = [45.0, 15.0, 165.0, 135.0, 285.0, 255.0];
    for (a, b) in deg.iter().zip(want) {
        assert!((a - b).abs() < 1e-12, "{deg:?}");
    }
}

#[test]
fn default_geometry_is_well_conditioned_at_rest() {
    let c = platform().condition_number(&Pose::rest());
    assert!(c.is_finite() && c < 10.0, "condition number {c}");
    // phi_T = phi_B is the singular choice the default avoids.
    let s = Platform::new(0.35, 0.25, std::f64::consts::PI / 6.0, std::f64::consts::PI / 6.0, Vector3::new(0.701, 0.4995, 0.0)).unwrap();
    assert!(s.condition_number(&Pose::rest()) > 1e6);
}

#[test]
fn rest_pose_round_trips() {
    let p = platform();
    let rest = Pose::rest();
    let legs = p.inverse(&rest).unwrap();
    assert!(legs.iter().all(|&l| l > 0.5 && l < 0.8), "{legs:?}");
    // From a warm start 20 mm and ~3 deg away.
    let warm = Pose::from_rpy(rest.p + Vector3::new(0.02, -0.01, 0.015), rest.rpy() + Vector3::new(0.05, -0.03, 0.04));
    let sol = p.forward_with(&legs, &warm, &FkOptions::default()).unwrap();
    let (dp, dq) = pose_diff(&sol.pose, &rest);
    assert!(dp < 1e-12 && dq < 1e-12, "{dp:e} m, {dq:e} rad after {} iterations", sol.iterations);
}

/// Random reachable poses around the rest pose: +-40 mm, +-0.12 rad per axis.
fn arb_pose() -> impl Strategy<Value = Pose> {
    (prop::array::uniform3(-0.04f64..0.04), prop::array::uniform3(-0.12f64..0.12)).prop_map(|(dp, dr)| {
        let rest = Pose::rest();
        Pose::from_rpy(rest.p + Vector3::from(dp), rest.rpy() + Vector3::from(dr))
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// FK(IK(pose)) = pose and IK(FK(L)) = L to 1e-9, FK warm-started from the rest pose (the
    /// random pose is up to 69 mm and 12 deg per axis away from it).
    #[test]
    fn ik_and_fk_are_inverses(pose in arb_pose()) {
        let p = platform();
        let legs = p.inverse(&pose).unwrap();
        let back = p.forward(&legs, &Pose::rest()).unwrap();
        let (dp, dq) = pose_diff(&back, &pose);
        prop_assert!(dp < 1e-9 && dq < 1e-9, "pose error {dp:e} m, {dq:e} rad");
        let legs2 = p.inverse(&back).unwrap();
        for (a, b) in legs.iter().zip(&legs2) {
            prop_assert!((a - b).abs() < 1e-9, "legs {legs:?} vs {legs2:?}");
        }
    }

    /// Warm-started from the previous pose of a trajectory (the paper's use), FK tracks it.
    #[test]
    fn fk_tracks_a_trajectory(a in arb_pose(), b in arb_pose()) {
        let p = platform();
        let poses: Vec<Pose> = (0..=20).map(|i| {
            let t = i as f64 / 20.0;
            Pose::from_rpy(a.p * (1.0 - t) + b.p * t, a.rpy() * (1.0 - t) + b.rpy() * t)
        }).collect();
        let legs: Vec<[f64; 6]> = poses.iter().map(|x| p.inverse(x).unwrap()).collect();
        let back = p.forward_trajectory(&legs, &a).unwrap();
        for (x, y) in back.iter().zip(&poses) {
            let (dp, dq) = pose_diff(x, y);
            prop_assert!(dp < 1e-9 && dq < 1e-9);
        }
    }
}

#[test]
fn unreachable_leg_lengths_give_an_error() {
    let p = platform();
    // Top joints are within 0.5 m of each other (top diameter), base joints within 0.7 m, so
    // |t4 - b4| <= |t4 - t1| + |t1 - b1| + |b1 - b4| <= 0.5 + 0.5 + 0.7 = 1.7 m < 5 m: no pose
    // has these lengths.
    let legs = [0.5, 0.5, 0.5, 5.0, 5.0, 5.0];
    match p.forward(&legs, &Pose::rest()) {
        Err(KinematicsError::Unreachable { residual, .. }) => assert!(residual > 0.1, "{residual}"),
        other => panic!("expected Unreachable, got {other:?}"),
    }
    // All legs 1 cm: the top hexagon (radius 0.25) would have to coincide within 1 cm with the
    // base hexagon (radius 0.35).
    assert!(matches!(p.forward(&[0.01; 6], &Pose::rest()), Err(KinematicsError::Unreachable { .. })));
    // Out of iterations is its own error, not a panic.
    let opt = FkOptions { max_iterations: 1, ..FkOptions::default() };
    let legs = p.inverse(&Pose::from_rpy(Pose::rest().p + Vector3::new(0.03, 0.0, 0.0), Vector3::zeros())).unwrap();
    assert!(matches!(p.forward_with(&legs, &Pose::rest(), &opt), Err(KinematicsError::NoConvergence { iterations: 1, .. })));
}

#[test]
fn bad_numbers_are_rejected_without_panicking() {
    let p = platform();
    let rest = Pose::rest();
    let mut legs = p.inverse(&rest).unwrap();
    legs[2] = f64::NAN;
    assert!(matches!(p.forward(&legs, &rest), Err(KinematicsError::NotFinite { .. })));
    legs[2] = f64::INFINITY;
    assert!(matches!(p.forward(&legs, &rest), Err(KinematicsError::NotFinite { .. })));
    legs[2] = -0.5;
    assert!(matches!(p.forward(&legs, &rest), Err(KinematicsError::NonPositiveLeg { leg: 3, .. })));
    legs[2] = 0.0;
    assert!(matches!(p.forward(&legs, &rest), Err(KinematicsError::NonPositiveLeg { leg: 3, .. })));
    let legs = p.inverse(&rest).unwrap();
    let mut warm = rest;
    warm.p.y = f64::NAN;
    assert!(matches!(p.forward(&legs, &warm), Err(KinematicsError::NotFinite { .. })));
    assert!(matches!(p.inverse(&warm), Err(KinematicsError::NotFinite { .. })));
    let mut warm = rest;
    warm.q *= 2.0;
    assert!(matches!(p.forward(&legs, &warm), Err(KinematicsError::BadQuaternion(_))));
    assert!(matches!(Platform::new(0.35, f64::NAN, 0.5, 0.5, Vector3::zeros()), Err(KinematicsError::NotFinite { .. })));
    assert!(matches!(Platform::new(-0.35, 0.25, 0.5, 0.5, Vector3::zeros()), Err(KinematicsError::Geometry(_))));
}
