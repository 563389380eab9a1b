//! Simulate a scenario into a log: `simulate SCENARIO.toml OUT.mcap`.
//! (The `orthonav simulate` command calls the same library function.)

use orthonav_replay::{Scenario, log_info, simulate};
use std::path::Path;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    let (Some(scenario), Some(out)) = (args.get(1), args.get(2)) else {
        eprintln!("usage: simulate SCENARIO.toml OUT.mcap");
        return ExitCode::from(2);
    };
    let path = Path::new(scenario);
    let s = match Scenario::from_toml_file(path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let base = path.parent().unwrap_or(Path::new("."));
    let mut last = -1i32;
    let summary = simulate(&s, base, Path::new(out), &mut |f| {
        let pct = (f * 100.0) as i32;
        if pct / 10 != last / 10 {
            eprint!("{pct}% ");
            last = pct;
        }
    });
    eprintln!();
    match summary {
        Ok(sum) => {
            println!(
                "{} s simulated, track extent N {:.0}..{:.0} m, E {:.0}..{:.0} m, {} bytes",
                sum.duration_s,
                sum.track_extent_ne_m[0],
                sum.track_extent_ne_m[2],
                sum.track_extent_ne_m[1],
                sum.track_extent_ne_m[3],
                sum.file_bytes
            );
            match log_info(Path::new(out)) {
                Ok(info) => print!("{info}"),
                Err(e) => eprintln!("{e}"),
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{e}");
            ExitCode::from(2)
        }
    }
}
