//! `orthonav`: the command line (see `orthonav --help`).

use clap::Parser;
use orthonav::cli::{Cli, Command};
use orthonav::error::ServiceError;
use std::process::ExitCode;

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    match run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code() as u8)
        }
    }
}

fn run(command: Command) -> Result<(), ServiceError> {
    match command {
        Command::Simulate(a) => orthonav::commands::simulate(&a),
        Command::Info(a) => orthonav::commands::info(&a),
        Command::Replay(a) => orthonav::commands::replay(&a),
        Command::Match(a) => orthonav::match_cmd::run(&a),
        Command::Import(a) => orthonav::commands::import(&a),
        Command::Drift(a) => orthonav::drift::run(&a),
        Command::StaticDrift(a) => orthonav::static_drift::run(&a),
        Command::Noise(a) => orthonav::commands::noise(&a),
        Command::BenchLoop(a) => orthonav::bench_loop::run(&a),
        Command::Bench(a) => orthonav::commands::bench(&a),
    }
}
