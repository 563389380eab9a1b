//! Simulate a flight: `orthonav simulate`.

use crate::error::{Result, ServiceError};
use clap::Args;
use std::path::{Path, PathBuf};

/// `orthonav simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The scenario (TOML); paths in it are relative to its folder.
    pub scenario: PathBuf,
    /// The MCAP log to write.
    #[arg(short, long)]
    pub output: PathBuf,
}

/// `orthonav simulate`.
pub fn run(a: &SimulateArgs) -> Result<()> {
    let scenario = orthonav_replay::Scenario::from_toml_file(&a.scenario)
        .map_err(|e| ServiceError::input(&a.scenario, e))?;
    let base = a.scenario.parent().unwrap_or(Path::new("."));
    let bar = crate::progress::bar(true, 1000, "simulate");
    let summary = orthonav_replay::simulate(&scenario, base, &a.output, &mut |f| {
        bar.set_position((f * 1000.0) as u64)
    })
    .map_err(|e| ServiceError::input(&a.scenario, e))?;
    bar.finish_and_clear();
    println!(
        "wrote {} ({:.1} s of flight, {} bytes)",
        a.output.display(),
        summary.duration_s,
        summary.file_bytes
    );
    for (topic, n) in &summary.messages {
        println!("  {topic:<22} {n:>8}");
    }
    Ok(())
}
