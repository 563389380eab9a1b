//! The command line: one subcommand per use (see `orthonav --help`).

use clap::{Args, Parser, Subcommand, ValueEnum};
use orthonav_vision::map::BandSet;
use std::path::PathBuf;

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
    Simulate(SimulateArgs),
    /// Topics, schemas, message counts, rates and time range of a log; or a map's georeference.
    Info(InfoArgs),
    /// Replay a log through the service (GPS-denied after initialisation by default) and report
    /// the error against truth (simulated logs) or GPS (real logs).
    Replay(ReplayArgs),
    /// Match camera frames against a geo-referenced map: one frame, or a CSV of queries.
    Match(MatchArgs),
    /// Import an ArduPilot DataFlash (.bin) or PX4 ULog (.ulg) log into the orthonav schema.
    Import(ImportArgs),
    /// GPS-denied drift windows on a log with GPS: deny GPS for S seconds from every window start.
    Drift(DriftArgs),
    /// Free-INS drift of a log recorded at rest (no GPS needed): after 10, 30 and 60 s.
    StaticDrift(StaticDriftArgs),
    /// IMU noise report (Allan deviation) from a static log: noise densities and bias instability.
    Noise(NoiseArgs),
    /// Soft-real-time loop bench: deadline misses, latency percentiles and headroom on 2 cores.
    BenchLoop(BenchLoopArgs),
    /// Filter and vision micro-benchmarks, side by side with their peers.
    Bench(BenchArgs),
}

/// `orthonav simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// The scenario (TOML); paths in it are relative to its folder.
    pub scenario: PathBuf,
    /// The MCAP log to write.
    #[arg(short, long)]
    pub output: PathBuf,
}

/// `orthonav info`.
#[derive(Debug, Args)]
pub struct InfoArgs {
    /// The MCAP log, or a map (`.tif`/`.tiff` GeoTIFF, or `.png`/`.jpg` with a world file and
    /// `--crs`): its CRS, size, pixel size, corner and centre.
    pub log: PathBuf,
    /// EPSG code of a PNG/JPEG map's world file (a GeoTIFF names its own).
    #[arg(long)]
    pub crs: Option<u16>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav replay`.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The MCAP log (default: the embedded default flight, data/default.mcap).
    pub log: Option<PathBuf>,
    /// Service configuration (TOML); defaults for every field.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// GPS aids the filter until S seconds after the log start (default: right after the
    /// start-up alignment).
    #[arg(long, value_name = "S")]
    pub gps_denied_after: Option<f64>,
    /// Output folder for nav.mcap, trajectory.csv, report.json and the plots.
    #[arg(long, default_value = "out/replay")]
    pub out: PathBuf,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Pace the log against the wall clock; fixes that miss their fusion time are dropped late.
    #[arg(long)]
    pub realtime: bool,
    /// Speed factor of the real-time pacing.
    #[arg(long, default_value_t = 1.0, requires = "realtime")]
    pub speed: f64,
    /// Replay only the first S seconds of the log.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Without vision fixes (INS + baro only).
    #[arg(long)]
    pub no_vision: bool,
    /// Fault injection: replace this fraction of vision fixes by fixes 50–500 m off.
    #[arg(long, value_name = "FRACTION")]
    pub inject_wrong_fixes: Option<f64>,
    /// Fault injection: a camera outage of LEN seconds from START seconds (`START,LEN`).
    #[arg(long, value_name = "START,LEN")]
    pub camera_outage: Option<String>,
    /// Largest random delay added to each vision answer (ms); timing must not change the output.
    #[arg(long, hide = true, default_value_t = 0)]
    pub vision_jitter_ms: u64,
}

/// `orthonav match`.
#[derive(Debug, Args)]
pub struct MatchArgs {
    /// The geo-referenced map (GeoTIFF).
    #[arg(long)]
    pub map: PathBuf,
    /// The bands the camera records, as bands of the map: `luma` (R, G, B as one gray; a
    /// visible-light camera), `nir` (band 4; behind a near-infrared long-pass filter), `bandN`,
    /// or several matched together: `rgb` (bands 1-3), `rgbn` (1-4), or a list such as
    /// `band2,nir`. With several, the frame's first channels are those bands, in order.
    #[arg(long, visible_alias = "gray", default_value = "luma")]
    pub bands: BandSet,
    /// The map bands whose structure the frames are matched against (names as `--bands`);
    /// default: every band of the map file.
    #[arg(long, value_name = "BANDS")]
    pub structure_bands: Option<BandSet>,
    /// Box-average the map to about this pixel size (m) before matching, by a whole factor of
    /// its own: for maps much finer than the frame's ground resolution (default: as it is).
    #[arg(long)]
    pub map_pixel_m: Option<f64>,
    /// Camera intrinsics (TOML: width, height, fx, fy, cx, cy in pixels; optional k1, k2; optional
    /// vignetting, the share of light lost at the corners in `1 − v·r²`, and the frames' gamma,
    /// divided out before matching).
    #[arg(long)]
    pub camera: PathBuf,
    /// One camera frame (PNG/JPEG).
    #[arg(long, conflicts_with = "queries", requires_all = ["prior_east", "prior_north", "agl"])]
    pub frame: Option<PathBuf>,
    /// Prior east in the map file's CRS (m; degrees of longitude for a geographic map, which is
    /// matched on UTM and answered in degrees).
    #[arg(long, allow_negative_numbers = true)]
    pub prior_east: Option<f64>,
    /// Prior north in the map file's CRS (m; degrees of latitude for a geographic map).
    #[arg(long, allow_negative_numbers = true)]
    pub prior_north: Option<f64>,
    /// Height above ground (m).
    #[arg(long)]
    pub agl: Option<f64>,
    /// Roll (degrees).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub roll: f64,
    /// Pitch (degrees).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub pitch: f64,
    /// Yaw from the map file's grid north (true north for a geographic map), clockwise (degrees).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub yaw: f64,
    /// Search radius around the prior (m).
    #[arg(long, default_value_t = 100.0)]
    pub radius: f64,
    /// Batch of queries: a CSV with columns id, file, agl, roll_deg, pitch_deg, yaw_deg,
    /// prior_east, prior_north and, optionally, radius_m.
    #[arg(long)]
    pub queries: Option<PathBuf>,
    /// The matcher, to compare with the default (`go-tiles6`), e.g. `ncc` or `hausdorff`; an
    /// unknown name is refused with the list of known ones.
    #[arg(long)]
    pub matcher: Option<String>,
    /// One JSON object per line.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav import`.
#[derive(Debug, Args)]
pub struct ImportArgs {
    /// ArduPilot DataFlash (.bin) or PX4 ULog (.ulg).
    pub log: PathBuf,
    /// The MCAP log to write.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print the import report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav drift`.
#[derive(Debug, Args)]
pub struct DriftArgs {
    /// An MCAP log with IMU and GPS (e.g. from `orthonav import`).
    pub log: PathBuf,
    /// Length of each GPS-denied window (s).
    #[arg(long, default_value_t = 30.0)]
    pub deny_for: f64,
    /// Spacing of window starts (s).
    #[arg(long, default_value_t = 20.0)]
    pub every: f64,
    /// Service configuration (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder for the plot and report.
    #[arg(long, default_value = "out/drift")]
    pub out: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav static-drift`.
#[derive(Debug, Args)]
pub struct StaticDriftArgs {
    /// A log recorded at rest: MCAP, DataFlash (.bin) or ULog (.ulg).
    pub log: PathBuf,
    /// Levelling window at the start of the still stretch (s).
    #[arg(long, default_value_t = 2.0)]
    pub level_s: f64,
    /// Latitude (degrees) for gravity and the Earth rate when the log has neither an origin nor
    /// GPS fixes.
    #[arg(long, default_value_t = 45.0)]
    pub lat_deg: f64,
    /// Service configuration (TOML); only its filter section is used.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output folder for the plot and report.
    #[arg(long, default_value = "out/static-drift")]
    pub out: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav noise`.
#[derive(Debug, Args)]
pub struct NoiseArgs {
    /// A static log: MCAP, DataFlash (.bin) or ULog (.ulg).
    pub log: PathBuf,
    /// Output folder for the Allan-deviation plot and report.
    #[arg(long, default_value = "out/noise")]
    pub out: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `orthonav bench-loop`.
#[derive(Debug, Args)]
pub struct BenchLoopArgs {
    /// The MCAP log (default: data/default.mcap), looped when shorter than `--seconds`.
    pub log: Option<PathBuf>,
    /// Wall-clock length of the run (s); of each trial with `--find-max-speed`.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// Speed factor against the wall clock.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Replay camera frames at this rate (Hz, up to 25) instead of the log's.
    #[arg(long)]
    pub camera_rate: Option<f64>,
    /// Bisect the largest speed sustained for `--seconds` with no deadline miss and no late fix.
    #[arg(long)]
    pub find_max_speed: bool,
    /// Load test: a busy loop pinned to the vision core at a real-time priority above the vision
    /// thread (vision degrades to late fixes; the INS loop must not miss a deadline).
    #[arg(long)]
    pub hog_vision_core: bool,
    /// How the reader waits for each release: `spin` keeps the INS core busy between releases
    /// (no wake-up latency; one core's worth of CPU), `sleep` sleeps on a timer until just before it.
    #[arg(long, value_enum, default_value_t = ReleaseWait::Spin)]
    pub release_wait: ReleaseWait,
    /// With `--release-wait sleep`: how long before each release the reader stops sleeping and
    /// spins (µs); default 50 with real-time priority, 300 without.
    #[arg(long)]
    pub spin_us: Option<u64>,
    /// Output folder for the latency histogram (`imu_latency.png`) and the report
    /// (`bench_loop.json`).
    #[arg(long, default_value = "out/bench-loop")]
    pub out: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// How the bench's reader waits for the release time of each message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ReleaseWait {
    /// Busy-wait on the INS core as a normal thread at the highest nice level: the core never
    /// idles, so no release waits for a timer interrupt or for the hypervisor to wake the vCPU.
    Spin,
    /// Sleep on a timer as a SCHED_FIFO thread, spinning only for the last `--spin-us`.
    Sleep,
}

/// `orthonav bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}
