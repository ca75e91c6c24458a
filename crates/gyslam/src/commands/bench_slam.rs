//! `gyslam bench slam`: the paper's comparison tables on a suite of sequences. Every sequence
//! is run N times in every mode (`none`: plain RGB-D SLAM; `box`: GY-SLAM's filter; `box-depth`:
//! the depth-separated filter; `box-still`; any of them with `+check`: the geometric motion
//! check as well) and evaluated as evo would (ATE: APE with SE(3) alignment; RPE:
//! consecutive frames, no alignment, translation and rotation). Writes REPORT_DIR/report.md
//! (Tables 7, 8, 9 and 12 in the paper's layout), one CSV per table, runs.csv with every run,
//! and an ATE plot per sequence and mode; beyond the paper, every mode against every other over
//! the suite (across_sequences.csv) and per sequence over the runs (ate_spread.csv,
//! ate_rank_tests.csv: `bench_slam_spread`; every run in ate_spread.png).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use gy_eval::plot::{plot_result, PlotOptions};
use gy_eval::{Alignment, ApeOptions, EvalResult, PoseRelation, RpeOptions};
use gy_io::{StampOrder, Trajectory};
use indicatif::{ProgressBar, ProgressStyle};

use super::bench_slam_spread::{smallest_p, RankTest, Spread};
use super::bench_slam_spread_plot::{plot_spread, SequenceRuns};
use super::moving_inliers::MovingInlierStats;
use super::run::{median, run_sequence, MsPerFrame};
use super::run_detections::DynamicFilter;
use crate::cli::{BenchSlamArgs, RunArgs};
use crate::exit::BadInput;

/// A benchmark mode: the dynamic filter (`None`: no detector) and whether the geometric
/// motion check runs too (`+check` after the name).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Mode {
    filter: Option<DynamicFilter>,
    check: bool,
}

impl Mode {
    const NONE: Mode = Mode {
        filter: None,
        check: false,
    };

    fn parse(s: &str) -> Result<Mode, BadInput> {
        let s = s.trim();
        let (base, check) = match s.strip_suffix("+check") {
            Some(base) => (base, true),
            None => (s, false),
        };
        let filter = match base {
            "none" => None,
            "box" => Some(DynamicFilter::Box),
            "box-depth" => Some(DynamicFilter::BoxDepth),
            "box-still" => Some(DynamicFilter::BoxStill),
            _ => {
                return Err(BadInput(format!(
                    "--modes: unknown mode `{s}` (none, box, box-depth, box-still, each optionally with +check)"
                )))
            }
        };
        Ok(Mode { filter, check })
    }

    fn name(self) -> String {
        let base = self.filter.map_or("none", DynamicFilter::name);
        if self.check {
            format!("{base}+check")
        } else {
            base.to_string()
        }
    }
}

/// One run's figures (metres, degrees, ms).
#[derive(Debug, Clone)]
struct RunResult {
    ate_rmse: f64,
    ate_mean: f64,
    /// How the ATE was aligned: SE(3), or the first poses where SE(3) is degenerate (rpy).
    ate_alignment: &'static str,
    rpe_t_rmse: f64,
    rpe_t_mean: f64,
    rpe_r_rmse: f64,
    rpe_r_mean: f64,
    tracked: usize,
    frames: usize,
    maps: usize,
    ms: MsPerFrame,
    /// Tracking inliers on moving objects (simulator sequences only).
    moving: Option<MovingInlierStats>,
}

struct Cell {
    sequence: String,
    mode: Mode,
    runs: Vec<RunResult>,
}

pub fn run(args: BenchSlamArgs) -> Result<()> {
    if args.runs == 0 {
        return Err(BadInput("--runs must be at least 1".into()).into());
    }
    let modes: Vec<Mode> = args.modes.split(',').map(Mode::parse).collect::<Result<_, _>>()?;
    if modes.is_empty() {
        return Err(BadInput("--modes is empty".into()).into());
    }
    let sequences = suite_sequences(&args.suite, args.sequences.as_deref())?;
    std::fs::create_dir_all(args.out.join("plots")).with_context(|| format!("cannot create {}", args.out.display()))?;
    let total = sequences.len() * modes.len() * args.runs;
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} runs {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    let mut cells = Vec::new();
    for seq in &sequences {
        let name = seq.file_name().and_then(|n| n.to_str()).unwrap_or("?").to_string();
        let (reference, _) = Trajectory::read_tum_with(seq.join("groundtruth.txt"), StampOrder::AllowRepeats)
            .with_context(|| format!("{}: the ground truth", seq.display()))?;
        for &mode in &modes {
            let mut runs = Vec::new();
            for r in 0..args.runs {
                bar.set_message(format!("{name} {}", mode.name()));
                let out = args.out.join("runs").join(&name).join(mode.name()).join(r.to_string());
                let run_args = RunArgs {
                    sequence: seq.clone(),
                    settings: None,
                    out: out.clone(),
                    detector: if mode.filter.is_none() {
                        "none".into()
                    } else {
                        args.detector.clone()
                    },
                    no_dense: true,
                    sequential: args.sequential,
                    viewer: false,
                    max_frames: args.max_frames,
                    no_local_ba: false,
                    dynamic_filter: mode.filter.unwrap_or(DynamicFilter::Box),
                    motion_check: mode.check,
                    dense: Default::default(),
                };
                let stats = bar
                    .suspend(|| run_sequence(&run_args))
                    .with_context(|| format!("{name}, {}", mode.name()))?;
                let estimate = Trajectory::read_tum(out.join("trajectory.txt"))?;
                let (ate, alignment) = ate(&reference, &estimate).with_context(|| format!("{name}: ATE"))?;
                if r == 0 {
                    let png = args.out.join("plots").join(format!("{name}_{}_ate.png", mode.name()));
                    plot_result(&ate, &png, &PlotOptions::default())
                        .with_context(|| format!("writing {}", png.display()))?;
                }
                let rpe = |relation| {
                    gy_eval::rpe(
                        &reference,
                        &estimate,
                        &RpeOptions {
                            relation,
                            ..RpeOptions::default()
                        },
                    )
                };
                let rpe_t = rpe(PoseRelation::TranslationPart).with_context(|| format!("{name}: RPE"))?;
                let rpe_r = rpe(PoseRelation::RotationAngleDeg).with_context(|| format!("{name}: RPE"))?;
                runs.push(RunResult {
                    ate_rmse: ate.stats.rmse,
                    ate_mean: ate.stats.mean,
                    ate_alignment: alignment,
                    rpe_t_rmse: rpe_t.stats.rmse,
                    rpe_t_mean: rpe_t.stats.mean,
                    rpe_r_rmse: rpe_r.stats.rmse,
                    rpe_r_mean: rpe_r.stats.mean,
                    tracked: stats.tracked,
                    frames: stats.frames,
                    maps: stats.maps,
                    ms: stats.ms_per_frame.clone(),
                    moving: stats.inliers_on_moving.clone(),
                });
                bar.inc(1);
            }
            cells.push(Cell {
                sequence: name.clone(),
                mode,
                runs,
            });
        }
    }
    bar.finish_and_clear();
    let report = write_report(&args, &modes, &cells)?;
    println!("{report}");
    eprintln!("report: {}", args.out.join("report.md").display());
    Ok(())
}

/// The sequence folders of a suite (those with rgb.txt and groundtruth.txt), by name, or the
/// folder itself when it is one sequence.
fn suite_sequences(suite: &Path, only: Option<&str>) -> Result<Vec<PathBuf>> {
    let is_sequence = |p: &Path| p.join("rgb.txt").is_file() && p.join("groundtruth.txt").is_file();
    if is_sequence(suite) {
        return Ok(vec![suite.to_path_buf()]);
    }
    let entries = std::fs::read_dir(suite).map_err(|e| BadInput(format!("{}: {e}", suite.display())))?;
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_sequence(p))
        .collect();
    found.sort();
    if let Some(only) = only {
        let wanted: Vec<&str> = only.split(',').map(str::trim).collect();
        for w in &wanted {
            if !found.iter().any(|p| p.file_name().and_then(|n| n.to_str()) == Some(w)) {
                return Err(BadInput(format!("--sequences: no sequence `{w}` in {}", suite.display())).into());
            }
        }
        found.retain(|p| wanted.contains(&p.file_name().and_then(|n| n.to_str()).unwrap_or("")));
    }
    if found.is_empty() {
        return Err(BadInput(format!(
            "{}: no sequence folders (with rgb.txt and groundtruth.txt) in it",
            suite.display()
        ))
        .into());
    }
    Ok(found)
}

/// APE with SE(3) alignment, or with the first poses aligned where SE(3) is degenerate (a
/// camera that only rotates), as the project's docs report rpy sequences.
fn ate(reference: &Trajectory, estimate: &Trajectory) -> Result<(EvalResult, &'static str)> {
    let with = |alignment| {
        gy_eval::ape(
            reference,
            estimate,
            &ApeOptions {
                alignment,
                ..ApeOptions::default()
            },
        )
    };
    match with(Alignment::Se3) {
        Ok(r) => Ok((r, "se3")),
        Err(gy_eval::EvalError::Alignment(_)) => Ok((with(Alignment::Origin)?, "origin")),
        Err(e) => Err(e.into()),
    }
}

fn med(cell: &Cell, f: impl Fn(&RunResult) -> f64) -> f64 {
    let mut values: Vec<f64> = cell.runs.iter().map(f).collect();
    median(&mut values)
}

/// Improvement of `value` over the baseline, in percent (positive: better).
fn improvement(baseline: f64, value: f64) -> f64 {
    100.0 * (baseline - value) / baseline
}

/// One mode against another over a suite.
#[derive(Debug, Clone, PartialEq)]
struct HeadToHead {
    /// exp(mean(ln(a / b))) over the sequences where both have a positive figure.
    geometric_mean_ratio: f64,
    /// Sequences where `a`'s figure is lower.
    wins: usize,
    sequences: usize,
}

/// Mode `a` against mode `b` on `values[sequence][mode]` (`None`: not run). `None` when no
/// sequence has both.
fn head_to_head(values: &[Vec<Option<f64>>], a: usize, b: usize) -> Option<HeadToHead> {
    let pairs: Vec<(f64, f64)> = values
        .iter()
        .filter_map(|row| Some((row[a]?, row[b]?)))
        .filter(|&(x, y)| x > 0.0 && y > 0.0 && x.is_finite() && y.is_finite())
        .collect();
    if pairs.is_empty() {
        return None;
    }
    let log_mean = pairs.iter().map(|(x, y)| (x / y).ln()).sum::<f64>() / pairs.len() as f64;
    Some(HeadToHead {
        geometric_mean_ratio: log_mean.exp(),
        wins: pairs.iter().filter(|(x, y)| x < y).count(),
        sequences: pairs.len(),
    })
}

/// A table: its title, the RMSE and mean of a run, its CSV file.
type Metric = (&'static str, fn(&RunResult) -> f64, fn(&RunResult) -> f64, &'static str);

fn write_report(args: &BenchSlamArgs, modes: &[Mode], cells: &[Cell]) -> Result<String> {
    let sequences: Vec<&str> = {
        let mut v: Vec<&str> = cells.iter().map(|c| c.sequence.as_str()).collect();
        v.dedup();
        v
    };
    let cell = |s: &str, m: Mode| cells.iter().find(|c| c.sequence == s && c.mode == m);
    let mut md = String::new();
    writeln!(
        md,
        "# SLAM benchmark\n\n`gyslam bench slam --suite {} --runs {} --modes {}{}` (box modes: `--detector {}`). \
         Medians over the runs; ATE = APE with SE(3) alignment (first poses aligned where SE(3) is degenerate: {}); \
         RPE over consecutive frames without alignment (evo's defaults). Machine: {}.\n",
        args.suite.display(),
        args.runs,
        args.modes,
        if args.sequential { " --sequential" } else { "" },
        args.detector,
        {
            let origin: Vec<&str> = sequences
                .iter()
                .copied()
                .filter(|s| {
                    cells
                        .iter()
                        .any(|c| c.sequence == *s && c.runs.iter().any(|r| r.ate_alignment == "origin"))
                })
                .collect();
            if origin.is_empty() {
                "none".to_string()
            } else {
                origin.join(", ")
            }
        },
        machine()
    )?;
    let metrics: [Metric; 3] = [
        ("Table 7: ATE (m)", |r| r.ate_rmse, |r| r.ate_mean, "table7_ate.csv"),
        (
            "Table 8: translational RPE (m)",
            |r| r.rpe_t_rmse,
            |r| r.rpe_t_mean,
            "table8_rpe_trans.csv",
        ),
        (
            "Table 9: rotational RPE (deg)",
            |r| r.rpe_r_rmse,
            |r| r.rpe_r_mean,
            "table9_rpe_rot.csv",
        ),
    ];
    let others: Vec<Mode> = modes.iter().copied().filter(|m| *m != Mode::NONE).collect();
    let has_none = modes.contains(&Mode::NONE);
    for (title, rmse, mean, file) in metrics {
        let mut header = vec!["sequence".to_string()];
        for m in modes {
            header.push(format!("{} RMSE", m.name()));
            header.push(format!("{} mean", m.name()));
        }
        if has_none {
            for m in &others {
                header.push(format!("{} RMSE improvement %", m.name()));
                header.push(format!("{} mean improvement %", m.name()));
            }
        }
        let mut rows = Vec::new();
        for s in &sequences {
            let mut row = vec![s.to_string()];
            for &m in modes {
                match cell(s, m) {
                    Some(c) => {
                        row.push(format!("{:.5}", med(c, rmse)));
                        row.push(format!("{:.5}", med(c, mean)));
                    }
                    None => row.extend(["".to_string(), "".to_string()]),
                }
            }
            if let (true, Some(base)) = (has_none, cell(s, Mode::NONE)) {
                for &m in &others {
                    if let Some(c) = cell(s, m) {
                        row.push(format!("{:.1}", improvement(med(base, rmse), med(c, rmse))));
                        row.push(format!("{:.1}", improvement(med(base, mean), med(c, mean))));
                    }
                }
            }
            rows.push(row);
        }
        write_table(&mut md, title, &header, &rows)?;
        write_csv(&args.out.join(file), &header, &rows)?;
    }
    // Beyond the paper: every mode against every other over the whole suite. Single
    // sequences at a few mm swing by 10-40% with which static features happen to be drawn
    // (docs/BENCHMARKS.md), so a suite-wide ratio and win count say more than any one row.
    if sequences.len() > 1 && modes.len() > 1 {
        let ate: Vec<Vec<Option<f64>>> = sequences
            .iter()
            .map(|s| {
                modes
                    .iter()
                    .map(|&m| cell(s, m).map(|c| med(c, |r| r.ate_rmse)))
                    .collect()
            })
            .collect();
        // Every ordered pair once; the Markdown matrix and the long-form CSV both read it.
        let pairs: Vec<(usize, usize, HeadToHead)> = (0..modes.len())
            .flat_map(|a| (0..modes.len()).map(move |b| (a, b)))
            .filter(|(a, b)| a != b)
            .filter_map(|(a, b)| Some((a, b, head_to_head(&ate, a, b)?)))
            .collect();
        let mut header = vec!["mode".to_string()];
        header.extend(modes.iter().map(|m| format!("vs {}", m.name())));
        let rows: Vec<Vec<String>> = modes
            .iter()
            .enumerate()
            .map(|(a, m)| {
                let mut row = vec![m.name()];
                row.extend(
                    (0..modes.len()).map(|b| match pairs.iter().find(|&&(x, y, _)| (x, y) == (a, b)) {
                        Some((_, _, h)) => format!("{:.3} ({}/{})", h.geometric_mean_ratio, h.wins, h.sequences),
                        None => "-".to_string(),
                    }),
                );
                row
            })
            .collect();
        write_table(
            &mut md,
            "Across sequences: ATE RMSE, each mode against each other",
            &header,
            &rows,
        )?;
        writeln!(
            md,
            "Geometric mean over the sequences of the row mode's median ATE RMSE divided by the column \
             mode's (below 1: the row mode is better), and in brackets on how many sequences the row \
             mode's is lower.\n"
        )?;
        // The CSV in long form: one row per ordered pair of modes.
        let csv_header: Vec<String> = ["mode", "against", "geometric_mean_ate_ratio", "wins", "sequences"]
            .map(String::from)
            .to_vec();
        let csv_rows: Vec<Vec<String>> = pairs
            .iter()
            .map(|(a, b, h)| {
                vec![
                    modes[*a].name(),
                    modes[*b].name(),
                    format!("{:.4}", h.geometric_mean_ratio),
                    h.wins.to_string(),
                    h.sequences.to_string(),
                ]
            })
            .collect();
        write_csv(&args.out.join("across_sequences.csv"), &csv_header, &csv_rows)?;
    }
    write_spread(&mut md, args, modes, &sequences, cells)?;
    // Table 12: per-stage time.
    let header: Vec<String> = [
        "sequence",
        "mode",
        "detection ms",
        "load ms",
        "feature extraction ms",
        "track ms",
        "total ms",
        "tracked",
        "maps",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = Vec::new();
    for c in cells {
        rows.push(vec![
            c.sequence.clone(),
            c.mode.name().to_string(),
            format!("{:.2}", med(c, |r| r.ms.detect)),
            format!("{:.2}", med(c, |r| r.ms.load)),
            format!("{:.2}", med(c, |r| r.ms.orb)),
            format!("{:.2}", med(c, |r| r.ms.track)),
            format!("{:.2}", med(c, |r| r.ms.total)),
            format!("{:.0}/{}", med(c, |r| r.tracked as f64), c.runs[0].frames),
            format!("{:.0}", med(c, |r| r.maps as f64)),
        ]);
    }
    write_table(&mut md, "Table 12: time per frame (ms, medians)", &header, &rows)?;
    write_csv(&args.out.join("table12_timing.csv"), &header, &rows)?;
    // Beyond the paper: the filter's own measure, where the sequence knows what moves.
    if cells.iter().any(|c| c.runs.iter().any(|r| r.moving.is_some())) {
        let mut header = vec!["sequence".to_string()];
        header.extend(modes.iter().map(|m| format!("{} %", m.name())));
        let mut rows = Vec::new();
        for &s in &sequences {
            let mut row = vec![s.to_string()];
            for &m in modes {
                row.push(match cell(s, m) {
                    Some(c) if c.runs.iter().all(|r| r.moving.is_some()) => {
                        format!("{:.3}", med(c, |r| r.moving.as_ref().map_or(0.0, |v| v.share * 100.0)))
                    }
                    _ => "-".to_string(),
                });
            }
            rows.push(row);
        }
        write_table(
            &mut md,
            "Tracking inliers on moving objects (% of all inlier matches, by the simulator's instance masks, medians)",
            &header,
            &rows,
        )?;
        write_csv(&args.out.join("moving_inliers.csv"), &header, &rows)?;
    }
    // Every run.
    let header: Vec<String> = [
        "sequence",
        "mode",
        "run",
        "ate_rmse",
        "ate_mean",
        "ate_alignment",
        "rpe_t_rmse",
        "rpe_t_mean",
        "rpe_r_rmse_deg",
        "rpe_r_mean_deg",
        "tracked",
        "frames",
        "maps",
        "ms_detect",
        "ms_orb",
        "ms_track",
        "ms_total",
        "inliers",
        "inliers_on_moving",
        "inliers_at_moving_rim",
    ]
    .map(String::from)
    .to_vec();
    let rows: Vec<Vec<String>> = cells
        .iter()
        .flat_map(|c| {
            c.runs.iter().enumerate().map(move |(i, r)| {
                vec![
                    c.sequence.clone(),
                    c.mode.name().to_string(),
                    i.to_string(),
                    format!("{:.6}", r.ate_rmse),
                    format!("{:.6}", r.ate_mean),
                    r.ate_alignment.to_string(),
                    format!("{:.6}", r.rpe_t_rmse),
                    format!("{:.6}", r.rpe_t_mean),
                    format!("{:.6}", r.rpe_r_rmse),
                    format!("{:.6}", r.rpe_r_mean),
                    r.tracked.to_string(),
                    r.frames.to_string(),
                    r.maps.to_string(),
                    format!("{:.3}", r.ms.detect),
                    format!("{:.3}", r.ms.orb),
                    format!("{:.3}", r.ms.track),
                    format!("{:.3}", r.ms.total),
                    r.moving.as_ref().map_or(String::new(), |v| v.inliers.to_string()),
                    r.moving.as_ref().map_or(String::new(), |v| v.on_moving.to_string()),
                    r.moving.as_ref().map_or(String::new(), |v| v.at_moving_rim.to_string()),
                ]
            })
        })
        .collect();
    write_csv(&args.out.join("runs.csv"), &header, &rows)?;
    writeln!(
        md,
        "ATE plots (first run of each sequence and mode): `plots/<sequence>_<mode>_ate.png`."
    )?;
    let path = args.out.join("report.md");
    std::fs::write(&path, &md).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(md)
}

/// Beyond the paper: the runs' spread of ATE RMSE per sequence and mode, and each later mode
/// against each earlier one by a rank test over the runs (`bench_slam_spread`). Tables in
/// millimetres; ate_spread.csv and ate_rank_tests.csv in metres, long form.
fn write_spread(
    md: &mut String,
    args: &BenchSlamArgs,
    modes: &[Mode],
    sequences: &[&str],
    cells: &[Cell],
) -> Result<()> {
    let ate_of = |s: &str, m: Mode| -> Option<Vec<f64>> {
        cells
            .iter()
            .find(|c| c.sequence == s && c.mode == m)
            .map(|c| c.runs.iter().map(|r| r.ate_rmse).collect())
    };
    let pairs: Vec<(usize, usize)> = (0..modes.len())
        .flat_map(|later| (0..later).map(move |earlier| (later, earlier)))
        .collect();
    let mut header = vec!["sequence".to_string()];
    header.extend(modes.iter().map(|m| m.name()));
    header.extend(
        pairs
            .iter()
            .map(|&(a, b)| format!("{} vs {}", modes[a].name(), modes[b].name())),
    );
    let (mut rows, mut spread_rows, mut test_rows) = (Vec::new(), Vec::new(), Vec::new());
    let mut runs: Vec<SequenceRuns> = Vec::new();
    for &s in sequences {
        // Each mode's runs of this sequence, once for the table, the tests and the plot.
        let ates: Vec<Option<Vec<f64>>> = modes.iter().map(|&m| ate_of(s, m)).collect();
        let mut row = vec![s.to_string()];
        for (&m, ate) in modes.iter().zip(&ates) {
            let spread = ate.as_ref().and_then(|v| Some((v.len(), Spread::of(v)?)));
            row.push(match spread {
                Some((n, sp)) => {
                    spread_rows.push(vec![
                        s.to_string(),
                        m.name(),
                        n.to_string(),
                        format!("{:.6}", sp.median),
                        format!("{:.6}", sp.min),
                        format!("{:.6}", sp.max),
                    ]);
                    format!("{:.2} [{:.2}-{:.2}]", sp.median * 1e3, sp.min * 1e3, sp.max * 1e3)
                }
                None => "-".to_string(),
            });
        }
        for &(a, b) in &pairs {
            let (Some(va), Some(vb)) = (&ates[a], &ates[b]) else {
                row.push("-".to_string());
                continue;
            };
            let Some(t) = RankTest::of(va, vb) else {
                row.push("-".to_string());
                continue;
            };
            let verdict = t.verdict(va.len(), vb.len());
            test_rows.push(vec![
                s.to_string(),
                modes[a].name(),
                modes[b].name(),
                format!("{:.4}", t.median_ratio),
                format!("{}", t.u),
                format!("{:.4}", t.p),
                verdict.to_string(),
            ]);
            let text = format!("{:.2}x, p {:.3}", t.median_ratio, t.p);
            row.push(if verdict == "within the spread" {
                text
            } else {
                format!("**{text}, {verdict}**")
            });
        }
        rows.push(row);
        runs.push(SequenceRuns {
            sequence: s.to_string(),
            modes: modes
                .iter()
                .zip(ates)
                .filter_map(|(m, ate)| Some((m.name(), ate?)))
                .collect(),
        });
    }
    write_table(
        md,
        "ATE RMSE over the runs (mm): median [min-max], and each mode against each other",
        &header,
        &rows,
    )?;
    writeln!(
        md,
        "\"A vs B\": A's median over B's, and the two-sided p of the Mann-Whitney U test over the runs \
         (bold: p < {}, A lower or higher than B by more than the runs' spread). With {} runs a side \
         the smallest p the test can give is {:.4}.\n",
        super::bench_slam_spread::SIGNIFICANCE,
        args.runs,
        smallest_p(args.runs, args.runs)
    )?;
    write_csv(
        &args.out.join("ate_spread.csv"),
        &["sequence", "mode", "runs", "median", "min", "max"].map(String::from),
        &spread_rows,
    )?;
    write_csv(
        &args.out.join("ate_rank_tests.csv"),
        &["sequence", "mode", "against", "median_ratio", "u", "p", "verdict"].map(String::from),
        &test_rows,
    )?;
    plot_spread(&runs, &args.out.join("ate_spread.png"))?;
    writeln!(md, "Every run's ATE RMSE: `ate_spread.png`.\n")?;
    Ok(())
}

fn write_table(md: &mut String, title: &str, header: &[String], rows: &[Vec<String>]) -> std::fmt::Result {
    writeln!(md, "## {title}\n")?;
    writeln!(md, "| {} |", header.join(" | "))?;
    writeln!(md, "|{}", "---|".repeat(header.len()))?;
    for r in rows {
        writeln!(md, "| {} |", r.join(" | "))?;
    }
    writeln!(md)
}

fn write_csv(path: &Path, header: &[String], rows: &[Vec<String>]) -> Result<()> {
    let mut text = header.join(",") + "\n";
    for r in rows {
        text += &(r.join(",") + "\n");
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// "N cores, CPU model, AMX or not" (CPU model from /proc/cpuinfo where there is one). AMX
/// decides the detector's precision and so its speed (docs/BENCHMARKS.md), and VMs often hide
/// the model behind a generic name.
fn machine() -> String {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let amx = if gy_detect::nn::ops::amx::available() {
        "AMX"
    } else {
        "no AMX"
    };
    format!("{cores} cores, {model}, {amx}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn head_to_head_is_a_geometric_mean_ratio_and_a_win_count() {
        // Three sequences, two modes; mode 1 halves the error on two and doubles it on one.
        let v = vec![
            vec![Some(0.004), Some(0.002)],
            vec![Some(0.010), Some(0.005)],
            vec![Some(0.001), Some(0.002)],
            vec![Some(0.003), None],
        ];
        let h = head_to_head(&v, 1, 0).unwrap();
        assert!((h.geometric_mean_ratio - 0.5f64.powf(1.0 / 3.0)).abs() < 1e-12, "{h:?}");
        assert_eq!((h.wins, h.sequences), (2, 3));
        let back = head_to_head(&v, 0, 1).unwrap();
        assert!((back.geometric_mean_ratio * h.geometric_mean_ratio - 1.0).abs() < 1e-12);
        assert_eq!(back.wins, 1);
        assert_eq!(
            head_to_head(&[vec![Some(0.0), Some(1.0)], vec![None, Some(1.0)]], 0, 1),
            None
        );
    }

    #[test]
    fn modes_parse_with_and_without_the_motion_check_and_keep_their_names() {
        for name in [
            "none",
            "box",
            "box-depth",
            "box-still",
            "none+check",
            "box+check",
            "box-still+check",
        ] {
            assert_eq!(Mode::parse(name).unwrap().name(), name);
        }
        let m = Mode::parse(" box+check ").unwrap();
        assert_eq!((m.filter, m.check), (Some(DynamicFilter::Box), true));
        assert_eq!(Mode::parse("none").unwrap(), Mode::NONE);
        for bad in ["magic", "box+", "+check", "box+check+check"] {
            assert!(Mode::parse(bad).is_err(), "{bad}");
        }
    }
}
