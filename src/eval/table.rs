//! Text of the evaluation: Table I in the paper's layout (NP, PE, OE, UT per
//! column, mean +- spread across seeds) beside the paper's own figures, and
//! the CSV files. Strings only; `cli::eval` writes them.

use crate::choice::Choice;
use std::fmt::Write as _;

use super::{CellResult, ColumnSummary, ScalingRow};

/// One column of the paper's Table I for a scenario: `(NP [K], PE [m], OE [deg], UT [s])`.
pub type PaperCell = (f64, f64, f64, f64);

/// The paper's Table I (MATLAB, i7 2.3 GHz): `(NP [K], PE [m], OE [deg], UT [s])`
/// per column MLD(L), MLD(G), MLD(G), RFS(L), RFS(G); `hallway` stands for its
/// real-robot column.
pub fn paper_table1(scenario: &str) -> Option<[PaperCell; 5]> {
    Some(match scenario {
        "hallway" => [
            (0.5, 0.26, 2.54, 0.023),
            (3.0, 22.9, 107.0, 0.060),
            (40.0, 0.31, 2.75, 0.600),
            (0.5, 0.26, 2.67, 0.065),
            (3.0, 0.26, 2.69, 0.320),
        ],
        "fig4" => [
            (0.5, 15.3, 67.0, 0.012),
            (5.0, 24.9, 68.8, 0.062),
            (100.0, 17.3, 72.8, 1.100),
            (0.5, 0.32, 4.58, 0.042),
            (5.0, 0.72, 9.17, 0.400),
        ],
        "fig9" => [
            (0.5, 0.27, 3.68, 0.027),
            (24.0, 48.8, 112.0, 0.760),
            (100.0, 26.9, 74.9, 3.340),
            (0.5, 0.11, 2.08, 0.062),
            (24.0, 2.35, 4.05, 2.620),
        ],
        _ => return None,
    })
}

fn np(k: usize) -> String {
    let v = k as f64 / 1000.0;
    if v >= 10.0 { format!("{v:.0}") } else { format!("{v:.2}") }
}

/// Table I in Markdown: for each scenario, our figures (mean +- std over seeds)
/// and, where the paper has the scenario, its figures in the row below.
pub fn table1_markdown(summaries: &[ColumnSummary]) -> String {
    let mut out = String::new();
    let mut scenarios: Vec<&str> = Vec::new();
    for s in summaries {
        if !scenarios.contains(&s.scenario.as_str()) {
            scenarios.push(&s.scenario);
        }
    }
    for scenario in scenarios {
        let cols: Vec<&ColumnSummary> = summaries.iter().filter(|s| s.scenario == scenario).collect();
        let _ = writeln!(
            out,
            "| {scenario} | metric | {} |",
            cols.iter().map(|c| c.column.label()).collect::<Vec<_>>().join(" | ")
        );
        let _ = writeln!(out, "|---|---|{}", "---|".repeat(cols.len()));
        let paper = paper_table1(scenario).filter(|_| cols.len() == 5);
        let row = |out: &mut String,
                   name: &str,
                   ours: &dyn Fn(&ColumnSummary) -> String,
                   theirs: Option<&dyn Fn(&PaperCell) -> String>| {
            let _ =
                writeln!(out, "| semloc | {name} | {} |", cols.iter().map(|c| ours(c)).collect::<Vec<_>>().join(" | "));
            if let (Some(p), Some(f)) = (paper, theirs) {
                let _ = writeln!(out, "| paper | {name} | {} |", p.iter().map(f).collect::<Vec<_>>().join(" | "));
            }
        };
        row(&mut out, "NP [K]", &|c| np(c.column.particles), Some(&|p| format!("{:.2}", p.0)));
        row(&mut out, "PE [m]", &|c| format!("{:.2} +- {:.2}", c.pe_m.mean, c.pe_m.std), Some(&|p| format!("{}", p.1)));
        row(
            &mut out,
            "OE [deg]",
            &|c| format!("{:.2} +- {:.2}", c.oe_deg.mean, c.oe_deg.std),
            Some(&|p| format!("{}", p.2)),
        );
        row(&mut out, "UT [s]", &|c| format!("{:.4}", c.ut_ms.mean / 1000.0), Some(&|p| format!("{}", p.3)));
        row(&mut out, "converged", &|c| format!("{}/{}", c.converged, c.seeds), None);
        out.push('\n');
    }
    out
}

/// One line per run.
pub fn results_csv(results: &[CellResult]) -> String {
    let mut out = String::from(
        "scenario,association,init,particles,filter,kidnap_frame,seed,frames,pe_m,oe_deg,convergence_frame,converged_by_s,rmse_after_convergence_m,self_converged_frame,lost_frames,reconverged_after_s,mean_particles,ut_median_ms,ut_mean_ms\n",
    );
    let opt = |v: Option<String>| v.unwrap_or_default();
    for r in results {
        let c = &r.cell;
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            c.scenario,
            c.column.association.name(),
            c.column.init.name(),
            c.column.particles,
            c.column.filter.name(),
            opt(c.kidnap_frame.map(|f| f.to_string())),
            c.seed,
            r.frames,
            r.pe_m,
            r.oe_deg,
            opt(r.convergence_frame.map(|f| f.to_string())),
            opt(r.converged_by_s.map(|f| f.to_string())),
            opt(r.rmse_after_convergence_m.map(|f| f.to_string())),
            opt(r.self_converged_frame.map(|f| f.to_string())),
            r.lost_frames.iter().map(|f| f.to_string()).collect::<Vec<_>>().join(" "),
            opt(r.reconverged_after_s.map(|f| f.to_string())),
            r.mean_particles,
            r.ut_median_ms,
            r.ut_mean_ms
        );
    }
    out
}

/// Seconds within which a run must have converged (10 frames under 1 m) to count (issue: "within 60 s").
pub const CONVERGE_WITHIN_S: f64 = 60.0;

/// The mean to 3 decimals, `-` for none.
fn mean(v: &[f64]) -> String {
    if v.is_empty() { "-".to_string() } else { format!("{:.3}", v.iter().sum::<f64>() / v.len() as f64) }
}

/// `mean +- std` to 2 decimals.
fn spread(v: &[f64]) -> String {
    let s = crate::stats::Spread::of(v);
    format!("{:.2} +- {:.2}", s.mean, s.std)
}

fn median_of(v: &[f64]) -> String {
    if v.is_empty() { "-".into() } else { format!("{:.1}", crate::stats::quantile(v, 0.5)) }
}

/// The global-localization study: per scenario and filter, how many seeds
/// converged within 60 s, when, and the accuracy after convergence.
pub fn global_markdown(results: &[CellResult]) -> String {
    let mut out = String::from(
        "| scenario | filter | particles (K, at most) | converged within 60 s | converged by (s), median | RMSE after convergence (m), mean over converged | PE all frames (m) | OE all frames (deg) | self-reported converged at (frame), median | mean particles | UT median (ms) |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (scenario, column, rs) in crate::eval::groups(results) {
        let within = rs.iter().filter(|r| r.converged_by_s.is_some_and(|t| t <= CONVERGE_WITHIN_S)).count();
        let by: Vec<f64> = rs.iter().filter_map(|r| r.converged_by_s).collect();
        let after: Vec<f64> = rs.iter().filter_map(|r| r.rmse_after_convergence_m).collect();
        let selfc: Vec<f64> = rs.iter().filter_map(|r| r.self_converged_frame.map(|f| f as f64)).collect();
        // The oracle runs no filter: no particles, status or update time.
        let filter = !column.filter.is_oracle();
        let or_dash = |s: String| if filter { s } else { "-".into() };
        let _ = writeln!(
            out,
            "| {scenario} | {} | {} | {within}/{} | {} | {} | {} | {} | {} | {} | {} |",
            column.filter.name(),
            or_dash(np(column.particles)),
            rs.len(),
            median_of(&by),
            mean(&after),
            spread(&rs.iter().map(|r| r.pe_m).collect::<Vec<_>>()),
            spread(&rs.iter().map(|r| r.oe_deg).collect::<Vec<_>>()),
            or_dash(median_of(&selfc)),
            or_dash(format!("{:.0}", rs.iter().map(|r| r.mean_particles).sum::<f64>() / rs.len().max(1) as f64)),
            or_dash(mean(&rs.iter().map(|r| r.ut_median_ms).collect::<Vec<_>>())),
        );
    }
    out
}

/// `lost` reports while the estimate is within the divergence distance of
/// the truth, and the frames from the first convergence on (the
/// sim-to-real study's false alarms and their denominator).
pub fn false_lost(r: &CellResult) -> (usize, usize) {
    let Some(c) = r.convergence_frame else { return (0, 0) };
    let near = crate::replay::DivergenceParams::default().diverge_m;
    let false_reports = r
        .lost_frames
        .iter()
        .filter(|f| **f >= c && r.position_errors_m.get(**f as usize - 1).is_some_and(|e| *e < near))
        .count();
    (false_reports, r.frames + 1 - c as usize)
}

/// The sim-to-real study: per scenario, start and filter, convergence,
/// accuracy after it, divergences and false `lost` reports.
pub fn realistic_markdown(results: &[CellResult]) -> String {
    let mut out = String::from(
        "| scenario | start | filter | particles (K, at most) | converged within 60 s | RMSE after convergence (m): mean over converged | worst run | diverged | false lost per 1,000 frames | PE all frames (m) | OE all frames (deg) | mean particles |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (scenario, column, rs) in crate::eval::groups(results) {
        let within = rs.iter().filter(|r| r.converged_by_s.is_some_and(|t| t <= CONVERGE_WITHIN_S)).count();
        let after: Vec<f64> = rs.iter().filter_map(|r| r.rmse_after_convergence_m).collect();
        let worst = after.iter().copied().fold(f64::NAN, f64::max);
        let diverged = rs.iter().filter(|r| !r.diverged_frames.is_empty()).count();
        let (lost, frames) = rs.iter().map(|r| false_lost(r)).fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        let _ = writeln!(
            out,
            "| {scenario} | {} | {} | {} | {within}/{} | {} | {} | {diverged}/{} | {} | {} | {} | {:.0} |",
            column.init.name(),
            column.filter.name(),
            np(column.particles),
            rs.len(),
            mean(&after),
            if worst.is_nan() { "-".into() } else { format!("{worst:.3}") },
            rs.len(),
            if frames == 0 {
                "-".into()
            } else {
                format!("{:.2} ({lost} in {frames})", 1000.0 * lost as f64 / frames as f64)
            },
            spread(&rs.iter().map(|r| r.pe_m).collect::<Vec<_>>()),
            spread(&rs.iter().map(|r| r.oe_deg).collect::<Vec<_>>()),
            rs.iter().map(|r| r.mean_particles).sum::<f64>() / rs.len().max(1) as f64,
        );
    }
    out
}

/// The kidnapping study: per filter, how fast the filter reported itself
/// lost (and how often it did before the kidnapping) and whether it
/// re-converged on the new pose within 60 s (an oracle never does: "-");
/// then, when the kidnapping oracle ran, its delays and false alarms at
/// other thresholds and the evidence of the first frames after the kidnapping.
pub fn kidnap_markdown(results: &[CellResult]) -> String {
    let mut out = format!(
        "| scenario | filter | kidnapped at frame | stopped reporting converged within {REPORT_WITHIN} frames | frames to that report, median | reported lost (frames after the kidnapping, median) | before the kidnapping, all runs: stopped reporting converged / reported lost | re-converged within 60 s | re-converged after (s), median | RMSE after re-convergence (m), mean |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (scenario, column, rs) in crate::eval::groups(results) {
        let kf = kidnap_frame(&rs);
        let to_report: Vec<f64> = rs.iter().filter_map(|r| first_after(&r.unconverged_frames, kf)).collect();
        let to_lost: Vec<f64> = rs.iter().filter_map(|r| first_after(&r.lost_frames, kf)).collect();
        let before = |f: fn(&CellResult) -> &Vec<u64>| {
            rs.iter().map(|r| f(r).iter().filter(|x| **x < kf).count()).sum::<usize>()
        };
        let reconverged = if column.filter.is_oracle() {
            "- | - | -".to_string()
        } else {
            let after: Vec<f64> = rs.iter().filter_map(|r| r.reconverged_after_s).collect();
            let rmse: Vec<f64> = rs
                .iter()
                .filter_map(|r| {
                    r.reconvergence_frame.and_then(|f| {
                        crate::stats::ErrorStats::of(&r.position_errors_m[f as usize - 1..]).map(|e| e.rmse)
                    })
                })
                .collect();
            format!(
                "{}/{} | {} | {}",
                after.iter().filter(|t| **t <= CONVERGE_WITHIN_S).count(),
                rs.len(),
                median_of(&after),
                if rmse.is_empty() {
                    "-".into()
                } else {
                    format!("{:.3}", rmse.iter().sum::<f64>() / rmse.len() as f64)
                },
            )
        };
        let _ = writeln!(
            out,
            "| {scenario} | {} | {kf} | {}/{} | {} | {}/{}: {} | {} / {} | {reconverged} |",
            column.filter.name(),
            within(&to_report),
            rs.len(),
            median_of(&to_report),
            to_lost.len(),
            rs.len(),
            median_of(&to_lost),
            before(|r| &r.unconverged_frames),
            before(|r| &r.lost_frames),
        );
    }
    out.push_str(&kidnap_oracle_markdown(results));
    out
}

/// Frames after the kidnapping within which a report counts as prompt.
const REPORT_WITHIN: u64 = 5;

/// How many of `delays` (frames) are within [`REPORT_WITHIN`].
fn within(delays: &[f64]) -> usize {
    delays.iter().filter(|d| **d <= REPORT_WITHIN as f64).count()
}

/// The kidnapping frame of a group's runs (0 when not kidnapped).
fn kidnap_frame(rs: &[&CellResult]) -> u64 {
    rs.first().and_then(|r| r.cell.kidnap_frame).unwrap_or(0) as u64
}

/// Frames from `kf` to the first of `frames` at or after it.
fn first_after(frames: &[u64], kf: u64) -> Option<f64> {
    frames.iter().find(|f| **f >= kf).map(|f| (f - kf) as f64)
}

/// The kidnapping oracle's runs among `results` at each of
/// `eval::kidnap::THRESHOLDS_NATS` (its CUSUM rerun on the stored ratios),
/// and per seed the evidence a prompt report could use: the peak of a
/// CUSUM started afresh at the kidnapping over the frames up to
/// [`REPORT_WITHIN`] after it. One table per scenario.
fn kidnap_oracle_markdown(results: &[CellResult]) -> String {
    let mut out = String::new();
    for (scenario, column, rs) in crate::eval::groups(results) {
        if column.filter != crate::eval::Filter::KidnapOracle {
            continue;
        }
        let kf = kidnap_frame(&rs);
        let _ = write!(
            out,
            "\nThe likelihood-ratio reference on {scenario} at other thresholds (the same runs; medians over the runs with an alarm after the kidnapping):\n\n| threshold (nats) | false alarms before the kidnapping, all runs | alarm within {REPORT_WITHIN} frames | frames to the alarm, median | frames to the alarm, per seed |\n|---|---|---|---|---|\n"
        );
        for h in crate::eval::kidnap::THRESHOLDS_NATS {
            let alarms: Vec<Vec<u64>> =
                rs.iter().map(|r| crate::eval::kidnap::cusum_alarms(&r.log_ratios_nats, h)).collect();
            let delays: Vec<Option<f64>> = alarms.iter().map(|a| first_after(a, kf)).collect();
            let found: Vec<f64> = delays.iter().flatten().copied().collect();
            let _ = writeln!(
                out,
                "| {h} | {} | {}/{} | {} | {} |",
                alarms.iter().map(|a| a.iter().filter(|f| **f < kf).count()).sum::<usize>(),
                within(&found),
                rs.len(),
                median_of(&found),
                rs.iter()
                    .zip(&delays)
                    .map(|(r, d)| format!("{}: {}", r.cell.seed, d.map_or("-".into(), |d| d.to_string())))
                    .collect::<Vec<_>>()
                    .join(", "),
            );
        }
        let peaks: Vec<String> = rs
            .iter()
            .map(|r| {
                format!(
                    "{}: {:.2}",
                    r.cell.seed,
                    crate::eval::kidnap::peak_cusum(&r.log_ratios_nats, kf as usize, REPORT_WITHIN as usize + 1)
                )
            })
            .collect();
        let _ = writeln!(
            out,
            "\nEvidence for a report within {REPORT_WITHIN} frames: the peak of the reference's CUSUM started afresh at the kidnapping, over frames {kf}-{} (nats; a report within {REPORT_WITHIN} frames at threshold h needs a peak of at least h), per seed: {}.",
            kf + REPORT_WITHIN,
            peaks.join(", ")
        );
    }
    out
}

/// Fig. 6 as CSV: iteration, then position and orientation RMSE per curve.
pub fn fig6_csv(curves: &[(String, super::RmseCurve)]) -> String {
    let mut out = String::from("iteration");
    for (name, _) in curves {
        let _ = write!(out, ",{name} position_rmse_m,{name} orientation_rmse_deg");
    }
    out.push('\n');
    let frames = curves.iter().map(|c| c.1.len()).max().unwrap_or(0);
    for k in 0..frames {
        let _ = write!(out, "{}", k + 1);
        for (_, rows) in curves {
            match rows.get(k) {
                Some((_, p, o)) => {
                    let _ = write!(out, ",{p},{o}");
                }
                None => out.push_str(",,"),
            }
        }
        out.push('\n');
    }
    out
}

/// The scaling study as CSV.
pub fn scaling_csv(rows: &[ScalingRow]) -> String {
    let mut out = String::from("scenario,method,particles,median_ms,objects_per_frame,detections_per_frame,error\n");
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{},{},{:.2},{:.2},{}",
            r.scenario,
            r.method,
            r.particles,
            r.median_ms.map_or(String::new(), |v| v.to_string()),
            r.objects_per_frame,
            r.detections_per_frame,
            r.error.as_deref().unwrap_or("").replace([',', '\n', '"'], " ")
        );
    }
    out
}
