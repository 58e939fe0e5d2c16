//! `qekf simulate`: a simulated sensor trace (trace.csv format), and optionally its truth, from a
//! truth trajectory or the generated `long` run (see [`crate::simulate`]).

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use clap::Args;

use super::progress_bar;
use crate::output;
use crate::platform::{Platform, Pose};
use crate::setup::{Setup, VENDORED_SETUP};
use crate::simulate::{
    long_truth_with_progress, simulate, write_trace, CameraNoise, LongParams, NoiseModel, NoiseSource, RateFrame, Scenario, SimConfig, Truth,
};

/// `qekf simulate`: write a simulated trace (and its truth).
#[derive(Args, Clone, Debug)]
pub struct SimulateArgs {
    /// Truth trajectory (`expNN_truth.csv` format). Required for `normal` and `marker-loss`;
    /// for `long` its first pose is the rest pose (default: the vendored rest pose).
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Which experiment to simulate.
    #[arg(long, value_enum, default_value_t = Scenario::Normal)]
    pub scenario: Scenario,
    /// Seed of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Multiplies every noise standard deviation (0: noise off, the measurement equations hold
    /// exactly).
    #[arg(long, default_value_t = 1.0)]
    pub noise_scale: f64,
    /// Where the noise covariances come from.
    #[arg(long, value_enum, default_value_t = NoiseSource::Setup)]
    pub noise: NoiseSource,
    /// Pixel noise standard deviation (px) instead of the noise the filter's camera covariance
    /// implies (~0.06 px).
    #[arg(long)]
    pub pixel_noise: Option<f64>,
    /// Round pixel centroids to integers, like the real camera data.
    #[arg(long)]
    pub round_pixels: bool,
    /// Frame of the state's omega/alpha (body: what the filter's state transition implies).
    #[arg(long, value_enum, default_value_t = RateFrame::Body)]
    pub rate_frame: RateFrame,
    /// Setup file (camera, IMU, markers, biases, noise).
    #[arg(long, default_value = VENDORED_SETUP)]
    pub setup: PathBuf,
    /// Length of the generated `long` run (samples; at most 1,000,000, the trace loader's limit).
    #[arg(long, default_value_t = 600, value_parser = clap::value_parser!(u64).range(2..=crate::trace::MAX_SAMPLES as u64))]
    pub long_samples: u64,
    /// Where to write the simulated trace (trace.csv format).
    #[arg(long)]
    pub out: PathBuf,
    /// Where to write the truth (expNN_truth.csv format).
    #[arg(long)]
    pub truth_out: Option<PathBuf>,
}

/// Runs `qekf simulate`.
pub fn run(args: &SimulateArgs) -> Result<()> {
    if !args.noise_scale.is_finite() || args.noise_scale < 0.0 {
        bail!("--noise-scale must be a finite non-negative number, got {}", args.noise_scale);
    }
    let inputs: Vec<(&str, &Path)> =
        std::iter::once(("--setup", args.setup.as_path())).chain(args.truth.iter().map(|p| ("--truth", p.as_path()))).collect();
    let outputs: Vec<(&str, &Path)> =
        std::iter::once(("--out", args.out.as_path())).chain(args.truth_out.iter().map(|p| ("--truth-out", p.as_path()))).collect();
    output::check_outputs(&inputs, &outputs)?;
    let setup = Setup::load(&args.setup)?;
    let truth = match (args.scenario, &args.truth) {
        (Scenario::Long, t) => {
            let rest = match t {
                Some(path) => Truth::load(path)?.samples[0].pose(),
                None => Pose::rest(),
            };
            let platform = Platform::from_setup(&setup.platform)?;
            let params = LongParams { samples: args.long_samples as usize, ..LongParams::default() };
            let pb = progress_bar(params.samples, "forward kinematics");
            let truth = long_truth_with_progress(&platform, &rest, &params, |n| pb.set_position(n as u64 + 1))?;
            pb.finish_and_clear();
            truth
        }
        (_, Some(path)) => Truth::load(path)?,
        (s, None) => bail!("--truth is required for the {s:?} scenario"),
    };
    let mut noise = NoiseModel::from_source(&setup, args.noise);
    noise.scale = args.noise_scale;
    if let Some(px) = args.pixel_noise {
        noise.camera = CameraNoise::Pixel(px);
    }
    let cfg = SimConfig {
        noise,
        round_pixels: args.round_pixels,
        rate_frame: args.rate_frame,
        losses: args.scenario.loss_windows(),
        ..SimConfig::new(&setup, args.seed)
    };
    let sim = simulate(&setup, &truth, &cfg)?;
    output::write_file(&args.out, |w| write_trace(&sim.trace, w))?;
    let lost_imu = sim.trace.samples.iter().filter(|s| s.imu.is_none()).count();
    let lost_markers = sim.trace.samples.iter().filter(|s| s.markers_complete().is_none()).count();
    eprintln!(
        "wrote {} samples to {} ({:?} scenario, seed {}, noise {:?} x {}; IMU lost in {lost_imu}, markers incomplete in {lost_markers})",
        sim.trace.len(),
        args.out.display(),
        args.scenario,
        args.seed,
        args.noise,
        args.noise_scale
    );
    if let Some(path) = &args.truth_out {
        output::write_file(path, |w| sim.truth.write(w))?;
        eprintln!("wrote the truth to {}", path.display());
    }
    Ok(())
}
