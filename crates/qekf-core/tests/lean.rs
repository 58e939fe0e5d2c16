//! The fast path of the host share (`qekf_core::lean`) against the exact `Sum` code
//! (`host::*_exact`): the same words whenever it gives a result, at random states and at the
//! edges of its bounds (where a wrapped i64 sum would show as a different word).

use proptest::prelude::*;
use qekf_core::host::{self, HostConfig, Linearisation, SetupF64, State, Variant};
use qekf_core::lean::{self, LIM, Q_MAX, X};

fn config() -> HostConfig {
    HostConfig::from_f64(&SetupF64 {
        ts: 1.2,
        gravity: [0.0, 0.0, 9.81],
        r_imu: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        o_imu: [0.698, 0.499, 0.556],
        k_int: [[812.5, 0.0, 322.4], [0.0, 816.0, 239.4], [0.0, 0.0, 1.0]],
        r_cam: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
        markers: [[0.801, 0.4995, 0.0], [0.701, 0.3995, 0.0], [0.601, 0.4995, 0.0], [0.701, 0.5995, 0.1]],
        qx_diag: [1e-5; 25],
        qz_diag: [1e-3; 14],
    })
    .unwrap()
}

/// A word up to `bound` in magnitude, often exactly at it.
fn word(bound: u32) -> impl Strategy<Value = i32> {
    let b = bound as i32;
    prop_oneof![Just(b), Just(-b), (-b..=b), (any::<i32>(), 0..31u32).prop_map(|(v, s)| v >> s)]
}

fn zero() -> Linearisation {
    Linearisation { rows: 0, h: [0; 14], c: [[0; 25]; 14] }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn fast_path_equals_exact(q in prop::array::uniform4(word(Q_MAX)), rest in prop::array::uniform21(word(X)),
                              px in prop::array::uniform8(word(X)), corrected in any::<bool>(), camera in any::<bool>()) {
        let cfg = config();
        let mut x: State = [0; 25];
        x[..4].copy_from_slice(&q);
        x[4..].copy_from_slice(&rest);
        let px = [[px[0], px[1]], [px[2], px[3]], [px[4], px[5]], [px[6], px[7]]];
        let variant = if corrected { Variant::Corrected } else { Variant::Published };
        let markers = camera.then_some(&px);
        let mut lin = zero();
        if lean::linearise(&mut lin, &x, &cfg, variant, markers).is_some() {
            prop_assert_eq!(Ok(lin), host::linearise_exact(&x, &cfg, variant, markers));
        }
        prop_assert_eq!(host::linearise(&x, &cfg, variant, markers), host::linearise_exact(&x, &cfg, variant, markers));
        if let Some(p) = lean::predict(&x, &cfg) {
            prop_assert_eq!(Ok(p), host::predict_exact(&x, &cfg));
        }
        prop_assert_eq!(host::predict(&x, &cfg), host::predict_exact(&x, &cfg));
        let (mut a, mut b) = (x, x);
        prop_assert_eq!(host::normalise_quaternion(&mut a), host::normalise_quaternion_exact(&mut b));
        prop_assert_eq!(a, b);
    }
}

/// On an ordinary state (unit q, small rates, the vendored geometry) the fast path applies.
#[test]
fn fast_path_applies_to_ordinary_states() {
    let cfg = config();
    let mut x: State = [0; 25];
    x[0] = 1 << 30;
    x[host::idx::P] = 1 << 27;
    x[host::idx::OMEGA] = 1 << 20;
    let px = [[320 << 20, 240 << 20]; 4];
    let mut lin = zero();
    assert!(lean::linearise(&mut lin, &x, &cfg, Variant::Published, Some(&px)).is_some());
    assert_eq!(Ok(lin), host::linearise_exact(&x, &cfg, Variant::Published, Some(&px)));
    assert!(lean::predict(&x, &cfg).is_some());
    assert!(lean::normalise(&x[..4]).is_some());
    assert!(LIM > X);
}
