//! The command line: one subcommand per use, one file per subcommand (see `orthonav --help`).
//! Each file turns its arguments into library calls and prints the result; nothing in the
//! library imports these files.

pub mod bench;
pub mod bench_loop;
pub mod campaign;
pub mod drift;
pub mod import;
pub mod info;
pub mod live;
pub mod map;
pub mod r#match;
pub mod noise;
pub mod replay;
pub mod simulate;
pub mod static_drift;

use crate::error::Result;
use clap::{Parser, Subcommand};

/// GPS-denied UAV navigation: strapdown INS fused with orthophoto-matching position fixes in a
/// 12-state error-state Kalman filter, deterministically from a log replay clock.
///
/// Exit codes: 0 success; 1 the run finished but a stated bound failed; 2 bad input or usage.
/// Logs go to stderr; set RUST_LOG (e.g. RUST_LOG=debug) for more.
#[derive(Debug, Parser)]
#[command(name = "orthonav", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate a flight over a real orthophoto: truth, IMU, baro, GPS and camera into an MCAP log.
    Simulate(simulate::SimulateArgs),
    /// Topics, schemas, message counts, rates and time range of a log; or a map's georeference.
    Info(info::InfoArgs),
    /// Replay a log through the service (GPS-denied after initialisation by default) and report
    /// the error against truth (simulated logs) or GPS (real logs).
    Replay(replay::ReplayArgs),
    /// Match camera frames against a geo-referenced map: one frame, or a CSV of queries.
    Match(r#match::MatchArgs),
    /// Import an ArduPilot DataFlash (.bin) or PX4 ULog (.ulg) log into the orthonav schema.
    Import(import::ImportArgs),
    /// GPS-denied drift windows on a log with GPS: deny GPS for S seconds from every window start.
    Drift(drift::DriftArgs),
    /// Free-INS drift of a log recorded at rest (no GPS needed): after 10, 30 and 60 s.
    StaticDrift(static_drift::StaticDriftArgs),
    /// IMU noise report (Allan deviation) from a static log: noise densities and bias instability.
    Noise(noise::NoiseArgs),
    /// Soft-real-time loop bench: deadline misses, latency percentiles and headroom on 2 cores.
    BenchLoop(bench_loop::BenchLoopArgs),
    /// Filter and vision micro-benchmarks, side by side with their peers.
    Bench(bench::BenchArgs),
    /// Evaluation campaigns: plan a spec into jobs, run them here or on Slurm, reduce the reports.
    Campaign(campaign::CampaignArgs),
    /// Run on a companion computer: MAVLink in, position out to the autopilot, every input
    /// recorded for replay.
    Live(live::LiveArgs),
    /// Maps: prepare the levels a large map is matched at, so frames on new ground read them.
    Map(map::MapArgs),
}

/// Runs one subcommand.
pub fn run(command: Command) -> Result<()> {
    match command {
        Command::Simulate(a) => simulate::run(&a),
        Command::Info(a) => info::run(&a),
        Command::Replay(a) => replay::run(&a),
        Command::Match(a) => r#match::run(&a),
        Command::Import(a) => import::run(&a),
        Command::Drift(a) => drift::run(&a),
        Command::StaticDrift(a) => static_drift::run(&a),
        Command::Noise(a) => noise::run(&a),
        Command::BenchLoop(a) => bench_loop::run(&a),
        Command::Bench(a) => bench::run(&a),
        Command::Campaign(a) => campaign::run_command(&a),
        Command::Live(a) => live::run(&a),
        Command::Map(a) => map::run(&a),
    }
}
