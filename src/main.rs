//! The `qekf` command line (the commands live in [`qekf::cli`], one module each).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    match qekf::cli::run(qekf::cli::Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
