//! Where the innovation gate's default thresholds come from (the gate itself is
//! `qekf_core::gate`, shared by every engine).
//!
//! The published tuning is overconfident: on the vendored real trace the NIS the gate tests
//! (`qekf_core::gate::decide`: gyro given acc, acc given gyro, each marker given the IMU and
//! the other markers) has medians of about 8.8 (gyro, 3 rows), 4.0 (accelerometer, 3 rows) and
//! 86 (markers, 2 rows), where a consistent filter would give the chi-square medians 2.37 and
//! 1.39; with the paper's Table 6 sensor noise (40-500x the setup's Qz) they reach 81, 124 and
//! 100. A textbook quantile would reject honest data. So the default is a **scaled
//! chi-square** test, fitted to the data:
//!
//! ```text
//! tau_k = c_k * q_{n_k}(1 - ALPHA),   c_k = median(NIS_k on clean data) / median(chi2_{n_k})
//! ```
//!
//! i.e. the NIS of kind k is modelled as c_k times a chi-square with n_k degrees of freedom (its
//! median matched to the data), and the threshold is that model's `1 - ALPHA` quantile with
//! [`ALPHA`] = 1e-12, far out in the tail on purpose: the data's tails are heavier than the
//! model's (at 1e-6 the held-out Table-6 runs of `data/validation.toml` saw 29 rejections of
//! honest data, each a decision the fixed and f64 engines may take differently; at 1e-12, 2). The
//! clean data are [`DERIVATION_DATA`]: the vendored real trace and the three experiments'
//! truths simulated with the paper's Table 6 and Table 8 sensor noise (seed 1, integer pixels);
//! each kind takes the largest threshold over them (the noisiest sensors the filter is meant
//! to take without rejecting). [`derive_default_thresholds`] does it; `tests/gate.rs` checks
//! that `qekf_core::gate::DEFAULT_THRESHOLDS` is its result (rounded to three significant
//! digits).

use qekf_core::gate::{Kind, Thresholds, GROUPS};

use super::{engine::F64Published, replay, Filter, LossPolicy, Variant};
use crate::setup::Setup;
use crate::trace::Trace;

/// The false-alarm probability of the fitted scaled chi-square model.
pub const ALPHA: f64 = 1e-12;

/// Degrees of freedom (rows) of a kind's groups.
pub fn dof(kind: Kind) -> u32 {
    match kind {
        Kind::Gyro | Kind::Acc => 3,
        Kind::Marker => 2,
    }
}

/// Complementary error function (Numerical Recipes' `erfcc`, fractional error below 1.2e-7).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.26551223
        + t * (1.00002368
            + t * (0.37409196
                + t * (0.09678418
                    + t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// P(chi2_n > x) for n = 2 or 3.
pub fn chi2_survival(n: u32, x: f64) -> f64 {
    match n {
        2 => (-x / 2.0).exp(),
        3 => erfc((x / 2.0).sqrt()) + (2.0 * x / std::f64::consts::PI).sqrt() * (-x / 2.0).exp(),
        _ => panic!("chi2_survival: only 2 or 3 degrees of freedom (the gate's group sizes)"),
    }
}

/// The `1 - p` quantile of chi2_n (n = 2 or 3), by bisection.
pub fn chi2_upper_quantile(n: u32, p: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1000.0f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if chi2_survival(n, mid) > p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The leave-one-out NIS of every group of every update of a replay with the gate open
/// (nothing rejected), by kind.
#[derive(Debug, Clone, Default)]
pub struct NisSamples {
    pub by_kind: [Vec<f64>; 3],
}

impl NisSamples {
    /// Replays `trace` with the f64 filter (published covariance algebra, gyro rows of
    /// `variant`) and an open gate.
    pub fn collect(setup: &Setup, trace: &Trace, variant: Variant, policy: LossPolicy) -> NisSamples {
        let mut f = Filter::new(setup.clone(), variant, policy, F64Published::new(&Default::default())).with_gate(Some(Thresholds::OPEN));
        let r = replay(&mut f, trace, |_| {});
        let mut out = NisSamples::default();
        for rep in &r.reports {
            for g in 0..rep.gate.evaluated as usize {
                let v = rep.gate.nis[g];
                if v.is_finite() {
                    out.by_kind[GROUPS[g].kind as usize].push(v);
                }
            }
        }
        for v in &mut out.by_kind {
            v.sort_by(f64::total_cmp);
        }
        out
    }

    /// The `p` quantile (nearest rank) of a kind's samples.
    pub fn quantile(&self, kind: Kind, p: f64) -> Option<f64> {
        let v = &self.by_kind[kind as usize];
        (!v.is_empty()).then(|| v[((v.len() - 1) as f64 * p).round() as usize])
    }

    /// The thresholds of the fitted scaled chi-square rule (module doc), rounded to three
    /// significant digits. A kind without samples gets an infinite threshold.
    pub fn derive(&self) -> Thresholds {
        let tau = |k: Kind| match self.quantile(k, 0.5) {
            Some(med) => {
                let n = dof(k);
                round3(med / chi2_upper_quantile(n, 0.5) * chi2_upper_quantile(n, ALPHA))
            }
            None => f64::INFINITY,
        };
        Thresholds { gyro: tau(Kind::Gyro), acc: tau(Kind::Acc), marker: tau(Kind::Marker) }
    }
}

/// The clean data the default thresholds are fitted to (module doc): `None` is the vendored
/// trace, `Some((experiment, noise))` a simulation of that experiment's truth (seed 1, integer
/// pixels, normal scenario).
pub const DERIVATION_DATA: [Option<(u32, crate::simulate::NoiseSource)>; 7] = {
    use crate::simulate::NoiseSource::{Table6, Table8};
    [None, Some((1, Table6)), Some((2, Table6)), Some((3, Table6)), Some((1, Table8)), Some((2, Table8)), Some((3, Table8))]
};

/// The default thresholds: the rule on each of [`DERIVATION_DATA`], the largest per kind.
pub fn derive_default_thresholds(setup: &Setup) -> anyhow::Result<Thresholds> {
    use crate::simulate::{self, NoiseModel, SimConfig, Truth};
    let mut out = Thresholds { gyro: 0.0, acc: 0.0, marker: 0.0 };
    for d in DERIVATION_DATA {
        let trace = match d {
            None => Trace::vendored()?,
            Some((n, noise)) => {
                let truth = Truth::load(simulate::vendored_truth(n))?;
                let cfg = SimConfig { noise: NoiseModel::from_source(setup, noise), round_pixels: true, ..SimConfig::new(setup, 1) };
                simulate::simulate(setup, &truth, &cfg)?.trace
            }
        };
        let t = NisSamples::collect(setup, &trace, Variant::Published, LossPolicy::ReuseLast).derive();
        out = Thresholds { gyro: out.gyro.max(t.gyro), acc: out.acc.max(t.acc), marker: out.marker.max(t.marker) };
    }
    Ok(out)
}

/// Rounds to three significant digits.
pub fn round3(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let e = v.abs().log10().floor() as i32 - 2;
    let s = 10f64.powi(e);
    (v / s).round() * s
}
