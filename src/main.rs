//! The `qekf` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand, ValueEnum};

use qekf::ekf::{self, CovForm, CovarianceEngine, Filter, LossPolicy, Variant};
use qekf::output;
use qekf::setup::{Setup, VENDORED_SETUP};
use qekf::trace::{Trace, VENDORED_TRACE};

#[derive(Parser)]
#[command(name = "qekf", version, about = "Quaternion EKF pose estimation with an FPGA coprocessor")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Engine {
    /// The published covariance algebra in f64 (reproduces reference_states.csv).
    F64,
}

#[derive(Subcommand)]
enum Command {
    /// Replay a trace through the filter and write or summarise the states.
    Replay {
        /// Setup file (constants of the platform and filter).
        #[arg(long, default_value = VENDORED_SETUP)]
        setup: PathBuf,
        /// Sensor trace in the documented CSV format.
        #[arg(long, default_value = VENDORED_TRACE)]
        trace: PathBuf,
        /// Which engine runs the hot spots.
        #[arg(long, value_enum, default_value_t = Engine::F64)]
        engine: Engine,
        /// Gyro-row Jacobian as published, or corrected.
        #[arg(long, value_enum, default_value_t = Variant::Published)]
        variant: Variant,
        /// Covariance update form of the f64 engine (published: (I - K C) P).
        #[arg(long, value_enum, default_value_t = CovForm::Published)]
        cov_form: CovForm,
        /// What to do when IMU samples or markers are lost.
        #[arg(long, value_enum, default_value_t = LossPolicy::ReuseLast)]
        loss_policy: LossPolicy,
        /// Write the states CSV (header of reference_states.csv) here instead of a summary.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Replay { setup, trace, engine, variant, cov_form, loss_policy, out } => {
            let setup = Setup::load(&setup)?;
            let trace_data = Trace::load(&trace)?;
            let vendored = same_file(&trace, VENDORED_TRACE.as_ref());
            match engine {
                Engine::F64 => {
                    let f = Filter::new(setup, variant, loss_policy, ekf::F64Published::with_form(&Default::default(), cov_form));
                    replay_and_report(f, &trace_data, vendored && variant == Variant::Published, out)
                }
            }
        }
    }
}

fn same_file(a: &std::path::Path, b: &std::path::Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

fn replay_and_report<E: CovarianceEngine>(mut f: Filter<E>, trace: &Trace, compare_reference: bool, out: Option<PathBuf>) -> Result<()> {
    let name = f.engine.name();
    let r = ekf::replay(&mut f, trace, |_| {});
    if let Some(path) = out {
        let file = std::fs::File::create(&path).with_context(|| format!("cannot create {}", path.display()))?;
        output::write_states(std::io::BufWriter::new(file), &r.rows).with_context(|| format!("cannot write {}", path.display()))?;
        eprintln!("wrote {} rows to {}", r.rows.len(), path.display());
        return Ok(());
    }
    let steps = r.stats.steps;
    println!("engine {name}, variant {:?}, loss policy {:?}", f.variant, f.policy);
    println!("steps: {steps} (trace {})", trace.source.display());
    println!("mean time per step: {:.2} us", r.step_seconds / steps.max(1) as f64 * 1e6);
    let (p, rpy) = ekf::filter::pose_mm_deg(&f.x);
    println!("final position: x {:.3} mm, y {:.3} mm, z {:.3} mm", p[0], p[1], p[2]);
    println!("final attitude: roll {:.4} deg, pitch {:.4} deg, yaw {:.4} deg", rpy[0], rpy[1], rpy[2]);
    let st = &r.stats;
    println!(
        "lost input: imu reused {}, imu absent {}, markers reused {}, camera rows dropped {}; failed updates {}",
        st.imu_reused, st.imu_absent, st.camera_reused, st.camera_absent, st.failures
    );
    if compare_reference {
        let reference = output::read_states(output::VENDORED_REFERENCE)?;
        let tol = output::REFERENCE_TOLERANCE;
        match output::compare(&r.rows, &reference, tol) {
            Ok(d) => {
                let verdict = if d.ratio <= 1.0 { "matches" } else { "DOES NOT match" };
                println!(
                    "reference_states.csv: {verdict} (tolerance {:e} rel / {:e} abs); largest deviation at k = {}, {}: {:e} vs {:e} ({:.3} of tolerance)",
                    tol.rel, tol.abs, d.k, d.column, d.ours, d.reference, d.ratio
                );
                let (dp, da) = r.rows.iter().zip(&reference).fold((0.0f64, 0.0f64), |(mp, ma), (a, b)| {
                    let (p, q) = ekf::filter::pose_deviation(&a.x, &b.x);
                    (mp.max(p), ma.max(q))
                });
                println!("largest pose deviation from the reference: {dp:.3e} mm, {da:.3e} deg");
            }
            Err(e) => println!("reference_states.csv: cannot compare ({e})"),
        }
    }
    Ok(())
}
