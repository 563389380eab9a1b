//! How the matcher's trust trades fixes for precision: pooled precision of accepted fixes and
//! recall against `min_peak_z`, per frames' year and height, from the per-frame CSVs of
//! `scripts/vision_acceptance.sh`.
//!
//! ```text
//! OUT=out/trust scripts/vision_acceptance.sh "1 2 3 4 5 6 7 8 9 10 11 12" go-tiles6 -- --min-peak-z 0
//! OUT=out/null scripts/vision_acceptance.sh "1 2 3 4 5 6 7 8 9 10 11 12" go-tiles6 -- --min-peak-z 0 --null-offset-m 300
//! cargo run --release --example trust_curve -- out/trust [--png out/trust/trust_curve.png]
//!     [--matcher go-tiles6] [--bound 0.99] [--null out/null]
//! ```
//!
//! The evaluation must run with `--min-peak-z 0`, so that every fix the other rules accept is
//! in the CSV with its `peak_z`; a threshold `t` then accepts the rows with `z ≥ t`. Precision
//! is pooled over the seeds (right fixes / accepted fixes, right = error < 10 m), recall is
//! right accepted fixes / frames. Prints the curve at a few thresholds and the threshold the rule
//! of `LocateConfig::min_peak_z` gives (the smallest from 3.5 in steps of 0.5 whose 95 %
//! Clopper–Pearson lower bound of precision is at least the bound and, with `--null`, that
//! accepts at most 2 % of the frames told a place outside the window), and draws the curve into the
//! PNG with the acceptance bound and the two default thresholds (large and small footprint) marked.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::Parser;
use orthonav_vision::locate::LocateConfig;

/// One frame's outcome under the evaluation's rules other than `min_peak_z`.
struct Row {
    accepted: bool,
    z: f64,
    right: bool,
}

/// Thresholds printed per cell.
const PRINTED: [f64; 5] = [3.5, 4.0, 4.5, 5.0, 5.5];

/// Thresholds scanned: 3.0 to 7.0 in steps of 0.1.
fn thresholds() -> impl Iterator<Item = f64> {
    (30..=70).map(|k| k as f64 / 10.0)
}

/// (precision, recall, accepted) of one group at threshold `t`.
fn curve_at(rows: &[Row], t: f64) -> (f64, f64, usize) {
    let acc: Vec<&Row> = rows.iter().filter(|r| r.accepted && r.z >= t).collect();
    let right = acc.iter().filter(|r| r.right).count();
    let precision = if acc.is_empty() {
        1.0
    } else {
        right as f64 / acc.len() as f64
    };
    (
        precision,
        right as f64 / rows.len().max(1) as f64,
        acc.len(),
    )
}

/// One-sided 95 % Clopper–Pearson lower bound of a proportion, `right` of `n`: the `p` at
/// which `right` or more successes have probability 0.05 (bisection on the binomial tail).
fn clopper_pearson_lower_95(right: usize, n: usize) -> f64 {
    if right == 0 || n == 0 {
        return 0.0;
    }
    // P(X ≥ right | n, p), summed in log space from ln C(n, i).
    let tail = |p: f64| -> f64 {
        let (lp, lq) = (p.ln(), (1.0 - p).ln());
        let mut ln_c = 0.0f64; // ln C(n, 0)
        let mut sum = 0.0;
        for i in 0..=n {
            if i > 0 {
                ln_c += ((n - i + 1) as f64).ln() - (i as f64).ln();
            }
            if i >= right {
                sum += (ln_c + i as f64 * lp + (n - i) as f64 * lq).exp();
            }
        }
        sum
    };
    if right == n {
        return 0.05f64.powf(1.0 / n as f64);
    }
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if tail(mid) < 0.05 { lo = mid } else { hi = mid }
    }
    0.5 * (lo + hi)
}

/// Largest share of frames that may give a fix when the place is not in the search window.
const MAX_FALSE_FIX_RATE: f64 = 0.02;

/// Share of `null` frames (each told a place outside its window) that a threshold `t` still
/// accepts: every one a false fix.
fn false_fix_rate(null: &[Row], t: f64) -> f64 {
    null.iter().filter(|r| r.accepted && r.z >= t).count() as f64 / null.len().max(1) as f64
}

/// The rule `min_peak_z` is chosen by: the smallest threshold from 3.5 in steps of 0.5 whose
/// accepted fixes have a 95 % Clopper–Pearson lower bound of precision ≥ `bound` and, given
/// frames told a place outside the window (`null`), accepts at most [`MAX_FALSE_FIX_RATE`] of
/// them.
fn rule_threshold(rows: &[Row], null: Option<&[Row]>, bound: f64) -> Option<f64> {
    (0..=10).map(|k| 3.5 + 0.5 * k as f64).find(|&t| {
        let acc: Vec<&Row> = rows.iter().filter(|r| r.accepted && r.z >= t).collect();
        let right = acc.iter().filter(|r| r.right).count();
        clopper_pearson_lower_95(right, acc.len()) >= bound
            && null.is_none_or(|n| false_fix_rate(n, t) <= MAX_FALSE_FIX_RATE)
    })
}

/// Reads every `YEAR-AGL-SEED.csv` of `dir`, grouped by (year, AGL), for one matcher.
fn read_groups(dir: &Path, matcher: &str) -> Result<BTreeMap<(String, u32), Vec<Row>>, String> {
    let mut groups: BTreeMap<(String, u32), Vec<Row>> = BTreeMap::new();
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .collect();
    paths.sort();
    for path in paths {
        let name = path.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        let parts: Vec<&str> = name.split('-').collect();
        let [year, agl, _seed] = parts[..] else {
            continue;
        };
        let Ok(agl) = agl.parse::<u32>() else {
            continue;
        };
        let text =
            std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
        let col = |n: &str| {
            header
                .iter()
                .position(|h| *h == n)
                .ok_or_else(|| format!("{}: no column {n:?}", path.display()))
        };
        let (c_m, c_acc, c_z, c_err) = (
            col("matcher")?,
            col("accepted")?,
            col("z")?,
            col("error_m")?,
        );
        for line in lines {
            let f: Vec<&str> = line.split(',').collect();
            if f.get(c_m) != Some(&matcher) {
                continue;
            }
            let num = |c: usize| f.get(c).and_then(|s| s.parse::<f64>().ok());
            groups
                .entry((year.to_string(), agl))
                .or_default()
                .push(Row {
                    accepted: f.get(c_acc) == Some(&"true"),
                    z: num(c_z).unwrap_or(f64::NEG_INFINITY),
                    right: num(c_err).is_some_and(|e| e < 10.0),
                });
        }
    }
    if groups.is_empty() {
        return Err(format!(
            "{}: no YEAR-AGL-SEED.csv rows of matcher {matcher}",
            dir.display()
        ));
    }
    Ok(groups)
}

/// Draws precision (left) and recall (right) against the threshold.
fn plot(
    path: &Path,
    groups: &BTreeMap<(String, u32), Vec<Row>>,
    bound: f64,
    default_z: [f64; 2],
) -> Result<(), String> {
    use plotters::prelude::*;
    orthonav::report::plot::ensure_font();
    let err = |x: &dyn std::fmt::Display| format!("{}: {x}", path.display());
    let root = BitMapBackend::new(path, (1000, 420)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| err(&x))?;
    let panels = root.split_evenly((1, 2));
    let colors = orthonav::report::plot::SERIES_COLORS;
    let p_min = 0.95;
    for (panel, (title, y_range)) in panels.iter().zip([
        ("precision of accepted fixes", p_min..1.0005),
        ("recall", 0.0..1.0),
    ]) {
        let mut chart = ChartBuilder::on(panel)
            .caption(title, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(3.0..7.0, y_range.clone())
            .map_err(|x| err(&x))?;
        chart
            .configure_mesh()
            .x_desc("min_peak_z")
            .label_style(("sans-serif", 13))
            .max_light_lines(0)
            .draw()
            .map_err(|x| err(&x))?;
        let is_precision = y_range.start > 0.0;
        if is_precision {
            chart
                .draw_series(LineSeries::new(
                    [(3.0, bound), (7.0, bound)],
                    BLACK.mix(0.5).stroke_width(1),
                ))
                .map_err(|x| err(&x))?
                .label(format!("bound {bound}"))
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.mix(0.5)));
        }
        for z in default_z {
            chart
                .draw_series(LineSeries::new(
                    [(z, y_range.start), (z, y_range.end)],
                    BLACK.mix(0.3).stroke_width(1),
                ))
                .map_err(|x| err(&x))?;
        }
        for (((year, agl), rows), color) in groups.iter().zip(colors.iter().cycle()) {
            let color = *color;
            let pts: Vec<(f64, f64)> = thresholds()
                .map(|t| {
                    let (p, r, _) = curve_at(rows, t);
                    (t, if is_precision { p.max(p_min) } else { r })
                })
                .collect();
            let style = if *agl >= 600 {
                color.stroke_width(2)
            } else {
                color.mix(0.9).stroke_width(1)
            };
            chart
                .draw_series(LineSeries::new(pts, style))
                .map_err(|x| err(&x))?
                .label(format!("{year}, {agl} m"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 12))
            .position(if is_precision {
                SeriesLabelPosition::LowerRight
            } else {
                SeriesLabelPosition::UpperRight
            })
            .draw()
            .map_err(|x| err(&x))?;
    }
    root.present().map_err(|x| err(&x))
}

/// The command line; `--help` prints it.
#[derive(Parser)]
#[command(
    name = "trust_curve",
    about = "Precision and recall against min_peak_z from the per-frame CSVs (YEAR-AGL-SEED.csv) \
             that scripts/vision_acceptance.sh writes; run it with `-- --min-peak-z 0`"
)]
struct Args {
    /// Folder of the evaluation's per-frame CSVs.
    dir: PathBuf,
    /// The plot (default DIR/trust_curve.png).
    #[arg(long, value_name = "PATH")]
    png: Option<PathBuf>,
    /// Matcher whose rows are read (default: LocateConfig's default matcher).
    #[arg(long)]
    matcher: Option<String>,
    /// Lower bound of precision the rule asks for.
    #[arg(long, default_value_t = 0.99)]
    bound: f64,
    /// The same run with `--null-offset-m 300`, whose false-fix rate the rule bounds (≤ 2 %).
    #[arg(long, value_name = "NULL_DIR")]
    null: Option<PathBuf>,
}

fn main() -> Result<(), String> {
    let args = Args::parse();
    let dir = args.dir;
    let png = args.png.unwrap_or_else(|| dir.join("trust_curve.png"));
    let matcher = args
        .matcher
        .unwrap_or_else(|| LocateConfig::default().matcher);
    let bound = args.bound;
    let groups = read_groups(&dir, &matcher)?;
    let null = match &args.null {
        Some(d) => Some(read_groups(d, &matcher)?),
        None => None,
    };
    let rule = LocateConfig::default().min_peak_z;
    let default_z = [rule.large, rule.small];
    for ((year, agl), rows) in &groups {
        let lowest = rows
            .iter()
            .filter(|r| r.accepted)
            .map(|r| r.z)
            .fold(f64::INFINITY, f64::min);
        if lowest >= default_z[0].min(default_z[1]) {
            eprintln!(
                "warning: {year} {agl} m: no accepted fix below peak_z {}; was the evaluation run with --min-peak-z 0?",
                default_z[0].min(default_z[1])
            );
        }
        let cells: Vec<String> = PRINTED
            .iter()
            .map(|&t| {
                let (p, r, n) = curve_at(rows, t);
                format!("z≥{t:.1}: {p:.3} / {r:.3} ({n})")
            })
            .collect();
        let null_rows = null
            .as_ref()
            .and_then(|n| n.get(&(year.clone(), *agl)))
            .map(Vec::as_slice);
        let rule = rule_threshold(rows, null_rows, bound)
            .map_or("none".to_string(), |t| format!("{t:.1}"));
        let false_fixes = null_rows.map_or(String::new(), |n| {
            let rates: Vec<String> = PRINTED
                .iter()
                .map(|&t| format!("{:.1} %", 100.0 * false_fix_rate(n, t)))
                .collect();
            format!(" | false fixes: {}", rates.join(" / "))
        });
        println!(
            "{year} {agl} m, {} frames, precision / recall (accepted): {}{false_fixes} | by the rule: {rule}",
            rows.len(),
            cells.join(" | ")
        );
    }
    plot(&png, &groups, bound, default_z)?;
    println!("wrote {}", png.display());
    Ok(())
}
