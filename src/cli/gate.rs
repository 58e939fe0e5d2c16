//! `qekf gate`: the innovation gate's NIS statistics on a trace (the gate open, the published
//! f64 filter), the thresholds the fitted scaled chi-square rule gives for it, and with
//! `--derive-default` the default thresholds from the rule's data (`qekf::ekf::gate`).

use anyhow::Result;
use clap::Args;
use qekf_core::gate::{Kind, DEFAULT_THRESHOLDS};

use super::{FilterArgs, InputArgs};
use crate::ekf::gate::{chi2_upper_quantile, derive_default_thresholds, dof, NisSamples, ALPHA};

#[derive(Args, Clone, Debug)]
pub struct GateArgs {
    #[command(flatten)]
    pub inputs: InputArgs,
    #[command(flatten)]
    pub filter: FilterArgs,
    /// Also derive the default thresholds from their data (the vendored trace and the
    /// experiments simulated with Table 6 and Table 8 noise) and compare them with the built-in
    /// default.
    #[arg(long)]
    pub derive_default: bool,
}

pub fn run(a: &GateArgs) -> Result<()> {
    let (setup, trace) = a.inputs.load()?;
    let s = NisSamples::collect(&setup, &trace, a.filter.variant, a.filter.loss_policy);
    println!("NIS the gate tests (gyro | acc, acc | gyro, each marker | IMU + the other markers), gate open, {}:", trace.source.display());
    println!(
        "{:>7} {:>4} {:>7} {:>9} {:>9} {:>9} {:>9} {:>11} {:>10} {:>9}",
        "kind", "dof", "groups", "median", "p99", "max", "chi2 med", "inflation", "threshold", "setup's"
    );
    let th = s.derive();
    for k in Kind::ALL {
        let n = s.by_kind[k as usize].len();
        let q = |p| s.quantile(k, p).map_or("-".to_string(), |v| format!("{v:.2}"));
        let chi_med = chi2_upper_quantile(dof(k), 0.5);
        let infl = s.quantile(k, 0.5).map_or("-".to_string(), |m| format!("{:.2}", m / chi_med));
        println!(
            "{:>7} {:>4} {:>7} {:>9} {:>9} {:>9} {:>9.3} {:>11} {:>10} {:>9}",
            k.name(),
            dof(k),
            n,
            q(0.5),
            q(0.99),
            q(1.0),
            chi_med,
            infl,
            sig3(th.for_kind(k)),
            sig3(setup.gate.for_kind(k))
        );
    }
    println!("threshold = inflation x the chi-square {}-quantile (1 - {ALPHA:e}), 3 significant digits", 1.0 - ALPHA);
    if a.derive_default {
        let d = derive_default_thresholds(&setup)?;
        println!("default thresholds from their data: gyro {}, acc {}, marker {}", d.gyro, d.acc, d.marker);
        let same = d == DEFAULT_THRESHOLDS;
        println!(
            "built-in default (qekf_core::gate::DEFAULT_THRESHOLDS): gyro {}, acc {}, marker {} ({})",
            DEFAULT_THRESHOLDS.gyro,
            DEFAULT_THRESHOLDS.acc,
            DEFAULT_THRESHOLDS.marker,
            if same { "equal" } else { "DIFFERENT: update it" }
        );
    }
    Ok(())
}

/// A value rounded to three significant digits, printed without binary-fraction noise.
fn sig3(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return format!("{v}");
    }
    let decimals = (2 - v.abs().log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}
