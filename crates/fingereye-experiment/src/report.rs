//! The report: the paper's simulation tables (1: modalities, 2: continuous vs post-contact, 3: policy
//! interfaces, A: flat-decoder attention on rollouts) plus the plate-pose row, from the evaluation
//! summaries of an experiment folder, as mean ± std over training × evaluation seeds with the pooled
//! 95 % (Wilson) interval, the paper's numbers beside ours.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use fingereye_policy::Modality;
use serde::Serialize;

use crate::error::{ExperimentError, Result};
use crate::plan::{Plan, Stage};
use crate::spec::{Cell, Interface};
use crate::store::Store;

/// One evaluation's result.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalResult {
    /// Training seed.
    pub train_seed: u64,
    /// Evaluation seed.
    pub eval_seed: u64,
    /// Successful episodes.
    pub successes: usize,
    /// Episodes.
    pub episodes: usize,
    /// Flat-decoder attention (fractions): FE, wrist and proprio mass, proprio win rate.
    pub attention: Option<[f64; 4]>,
}

/// Mean ± std of success rates over runs, with the pooled interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// Mean of the per-run values (fractions).
    pub mean: f64,
    /// Sample standard deviation (n − 1) of the per-run values; 0 for one run.
    pub std: f64,
    /// Runs (training × evaluation seeds).
    pub runs: usize,
    /// Pooled successes.
    pub successes: usize,
    /// Pooled episodes.
    pub episodes: usize,
    /// Wilson 95 % interval of the pooled rate.
    pub ci95: [f64; 2],
}

/// Wilson score interval (95 %) of `k` successes in `n` trials.
pub fn wilson(k: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_963_984_540_054_f64;
    let (k, n) = (k as f64, n as f64);
    let p = k / n;
    let d = 1.0 + z * z / n;
    let c = (p + z * z / (2.0 * n)) / d;
    let h = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / d;
    [(c - h).max(0.0), (c + h).min(1.0)]
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, s)
}

impl Stat {
    /// The statistic of some evaluations (None when there are none).
    pub fn of(results: &[&EvalResult]) -> Option<Stat> {
        if results.is_empty() {
            return None;
        }
        let rates: Vec<f64> = results
            .iter()
            .map(|r| r.successes as f64 / r.episodes.max(1) as f64)
            .collect();
        let (mean, std) = mean_std(&rates);
        let successes = results.iter().map(|r| r.successes).sum();
        let episodes = results.iter().map(|r| r.episodes).sum();
        Some(Stat {
            mean,
            std,
            runs: results.len(),
            successes,
            episodes,
            ci95: wilson(successes, episodes),
        })
    }
}

/// The paper's number (percent, mean ± std).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PaperValue {
    /// Mean, %.
    pub mean: f64,
    /// Standard deviation, %.
    pub std: f64,
}

const fn pv(mean: f64, std: f64) -> Option<PaperValue> {
    Some(PaperValue { mean, std })
}

/// The paper's simulation success rates by (modality, interface, task).
pub fn paper_success(cell: &Cell, task: &str) -> Option<PaperValue> {
    let t = match task {
        "coin" => 0,
        "nut" => 1,
        "peg" => 2,
        _ => return None,
    };
    let gg = Interface::parse("GEnc+GDec").ok()?;
    let row: [Option<PaperValue>; 3] = if cell.interface == gg {
        match cell.modality {
            Modality::W => [pv(25.5, 8.3), pv(38.7, 23.2), pv(16.0, 6.6)],
            Modality::WM => [pv(56.4, 3.7), pv(84.4, 5.2), pv(36.5, 5.5)],
            Modality::WFE => [pv(65.6, 4.8), pv(88.2, 4.2), pv(43.8, 4.2)],
            Modality::WT => [pv(27.3, 6.8), pv(28.6, 5.1), pv(16.5, 7.4)],
            Modality::WFEP => return None,
        }
    } else if cell.modality == Modality::WFE {
        match cell.interface.name().as_str() {
            "FEnc+FDec" => [pv(43.6, 8.3), pv(83.7, 6.1), pv(18.2, 7.5)],
            "NoEnc+FDec" => [pv(48.6, 8.3), pv(80.7, 11.3), pv(26.6, 7.6)],
            "NoEnc+GDec" => [pv(54.9, 7.5), pv(88.9, 4.1), pv(33.5, 8.0)],
            "GEnc+FDec" => [pv(60.2, 9.1), pv(85.4, 5.5), pv(33.9, 5.3)],
            _ => return None,
        }
    } else {
        return None;
    };
    row[t]
}

/// The paper's Table A: FE, wrist, proprio mass and proprio win rate (%, mean ± std) by interface and task.
pub fn paper_attention(interface: &str, task: &str) -> Option<[PaperValue; 4]> {
    let p = |m, s| PaperValue { mean: m, std: s };
    Some(match (task, interface) {
        ("coin", "NoEnc+FDec") => [p(51.6, 0.4), p(12.9, 0.1), p(35.6, 0.4), p(18.9, 0.8)],
        ("coin", "FEnc+FDec") => [p(46.0, 0.1), p(10.5, 0.0), p(43.4, 0.1), p(37.6, 0.4)],
        ("nut", "NoEnc+FDec") => [p(31.3, 0.2), p(9.8, 0.2), p(59.0, 0.1), p(77.2, 0.4)],
        ("nut", "FEnc+FDec") => [p(48.8, 0.0), p(11.8, 0.0), p(39.5, 0.0), p(34.1, 0.1)],
        ("peg", "NoEnc+FDec") => [p(52.0, 0.3), p(10.1, 0.1), p(38.0, 0.3), p(22.8, 0.7)],
        ("peg", "FEnc+FDec") => [p(42.2, 0.0), p(7.8, 0.0), p(50.0, 0.1), p(61.0, 1.1)],
        _ => return None,
    })
}

/// Every evaluation result of a plan that is done, by (task, cell).
pub fn collect_results(
    plan: &Plan,
    store: &Store,
) -> Result<BTreeMap<(String, Cell), Vec<EvalResult>>> {
    let mut out: BTreeMap<(String, Cell), Vec<EvalResult>> = BTreeMap::new();
    for job in plan.stage_jobs(Stage::Eval) {
        if !store.is_done(job)? {
            continue;
        }
        let (Some(m), Some(i), Some(ts), Some(es)) =
            (&job.modality, &job.interface, job.train_seed, job.eval_seed)
        else {
            continue;
        };
        let cell = Cell {
            modality: m.parse()?,
            interface: Interface::parse(i)?,
        };
        let Some(summary) = job.publish.last() else {
            continue;
        };
        let path = store.root().join(&summary.published);
        let text = std::fs::read_to_string(&path).map_err(crate::error::io(&path))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|source| ExperimentError::Json {
                path: path.clone(),
                source,
            })?;
        let num = |k: &str| v.get(k).and_then(serde_json::Value::as_u64);
        let (Some(successes), Some(episodes)) = (num("successes"), num("episodes")) else {
            return Err(ExperimentError::Folder(format!(
                "{}: no successes/episodes",
                path.display()
            )));
        };
        let attention = attention_of(&v);
        out.entry((job.task.clone(), cell))
            .or_default()
            .push(EvalResult {
                train_seed: ts,
                eval_seed: es,
                successes: successes as usize,
                episodes: episodes as usize,
                attention,
            });
    }
    Ok(out)
}

/// FE, wrist, proprio mass and proprio win rate of a summary's flat-decoder attention.
fn attention_of(v: &serde_json::Value) -> Option<[f64; 4]> {
    let a = v.get("attention")?;
    let groups: Vec<&str> = a
        .get("groups")?
        .as_array()?
        .iter()
        .filter_map(serde_json::Value::as_str)
        .collect();
    let flat = a.get("flat")?;
    let mass: Vec<f64> = flat
        .get("mass")?
        .as_array()?
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    let of = |name: &str| {
        groups
            .iter()
            .position(|g| *g == name)
            .and_then(|i| mass.get(i).copied())
    };
    Some([
        of("fe")?,
        of("wrist")?,
        of("proprio")?,
        a.get("proprio_win_rate")?.as_f64()?,
    ])
}

/// Which rows a table has.
#[derive(Debug, Clone)]
struct TableDef {
    id: &'static str,
    title: &'static str,
    row_header: &'static str,
    rows: Vec<(String, Cell)>,
}

fn table_defs(plan: &Plan) -> Result<Vec<TableDef>> {
    let cells = plan.spec.cells()?;
    let default = Interface::parse(&plan.spec.default_interface)?;
    let modality_row = |m: Modality| {
        let c = Cell {
            modality: m,
            interface: default,
        };
        cells.contains(&c).then(|| (m.name().to_string(), c))
    };
    let rows = |ms: &[Modality]| ms.iter().filter_map(|&m| modality_row(m)).collect();
    let mut interfaces = Vec::new();
    for name in [
        "FEnc+FDec",
        "NoEnc+FDec",
        "NoEnc+GDec",
        "GEnc+FDec",
        "FEnc+GDec",
        "GEnc+GDec",
    ] {
        let c = Cell {
            modality: Modality::WFE,
            interface: Interface::parse(name)?,
        };
        let listed = plan
            .spec
            .interfaces
            .iter()
            .any(|i| Interface::parse(i).ok() == Some(c.interface));
        if cells.contains(&c) && listed {
            interfaces.push((name.to_string(), c));
        }
    }
    Ok(vec![
        TableDef {
            id: "table1",
            title: "Table 1: modality comparison (GEnc+GDec unless the spec says otherwise)",
            row_header: "Modalities",
            rows: rows(&[Modality::W, Modality::WM, Modality::WFE]),
        },
        TableDef {
            id: "table2",
            title: "Table 2: continuous vs post-contact sensing",
            row_header: "Modalities",
            rows: rows(&[Modality::W, Modality::WT, Modality::WFE]),
        },
        TableDef {
            id: "table3",
            title: "Table 3: policy interfaces (W+FE input, size-matched)",
            row_header: "Policy",
            rows: interfaces,
        },
        TableDef {
            id: "plate",
            title: "Plate pose: does the sensed ΔL add to the images? (not in the paper)",
            row_header: "Modalities",
            rows: rows(&[Modality::WFE, Modality::WFEP]),
        },
    ])
}

/// One row of the CSV.
#[derive(Debug, Clone, Serialize)]
pub struct CsvRow {
    /// Table id.
    pub table: String,
    /// Row label.
    pub row: String,
    /// Task, or `mean` over the tasks.
    pub task: String,
    /// Quantity: `success`, or for Table A `fe_mass`, `wrist_mass`, `proprio_mass`, `proprio_win_rate`.
    pub quantity: String,
    /// Our mean, %.
    pub mean: Option<f64>,
    /// Our std, %.
    pub std: Option<f64>,
    /// Runs pooled.
    pub runs: usize,
    /// Pooled interval low, %.
    pub ci_low: Option<f64>,
    /// Pooled interval high, %.
    pub ci_high: Option<f64>,
    /// The paper's mean, %.
    pub paper_mean: Option<f64>,
    /// The paper's std, %.
    pub paper_std: Option<f64>,
}

/// The report of a plan's done evaluations.
#[derive(Debug, Clone)]
pub struct Report {
    /// Markdown (every table).
    pub markdown: String,
    /// CSV rows (every table cell).
    pub csv: Vec<CsvRow>,
    /// Bar-chart data per success table: (id, title, row labels, tasks, `ours[row][task]`, `paper[row][task]`).
    pub charts: Vec<Chart>,
    /// Evaluations the plan has, and how many were found done.
    pub evals_done: (usize, usize),
}

/// One bar chart: rows × tasks, ours with error bars beside the paper's.
#[derive(Debug, Clone)]
pub struct Chart {
    /// File stem.
    pub id: String,
    /// Title.
    pub title: String,
    /// Row labels.
    pub rows: Vec<String>,
    /// Task labels.
    pub tasks: Vec<String>,
    /// Ours (mean, std) in %, per row per task.
    pub ours: Vec<Vec<Option<(f64, f64)>>>,
    /// The paper's (mean, std) in %, per row per task.
    pub paper: Vec<Vec<Option<(f64, f64)>>>,
}

fn task_title(t: &str) -> &str {
    match t {
        "coin" => "Coin",
        "nut" => "Nut Pick",
        "peg" => "Peg-in-Hole",
        other => other,
    }
}

fn pct(s: &Stat) -> String {
    format!(
        "{:.1} ± {:.1} [{:.0}–{:.0}]",
        s.mean * 100.0,
        s.std * 100.0,
        s.ci95[0] * 100.0,
        s.ci95[1] * 100.0
    )
}

fn paper_str(p: Option<PaperValue>) -> String {
    p.map(|p| format!("{:.1} ± {:.1}", p.mean, p.std))
        .unwrap_or_else(|| "–".into())
}

/// Builds the report. Every cell: our mean ± std over training × evaluation seeds with the pooled Wilson
/// 95 % interval in brackets, then the paper's mean ± std.
pub fn build(plan: &Plan, store: &Store) -> Result<Report> {
    let results = collect_results(plan, store)?;
    let tasks = &plan.spec.tasks;
    let mut md = String::new();
    let mut csv = Vec::new();
    let mut charts = Vec::new();
    let total = plan.stage_jobs(Stage::Eval).len();
    let done: usize = results.values().map(Vec::len).sum();
    let _ = writeln!(
        md,
        "# {}: simulation results\n\n{}\n\nSuccess rates in %: ours as mean ± std over {} training × {} evaluation seeds ({} rollouts each), the pooled 95 % Wilson interval in brackets; the paper's (3 × 3 seeds, 64 rollouts) beside. Evaluations done: {done} of {total}.\n",
        plan.spec.name,
        plan.spec.description.trim(),
        plan.spec.train_seeds.len(),
        plan.spec.eval_seeds.len(),
        plan.spec.eval.episodes
    );
    for def in table_defs(plan)? {
        // A table without the rows it compares says nothing (Table 2 without W+T, the plate table
        // without W+FE+P, a one-row comparison).
        let has = |label: &str| def.rows.iter().any(|(l, _)| l == label);
        let meaningful = match def.id {
            "table2" => has("W+T"),
            "plate" => has("W+FE+P"),
            _ => def.rows.len() >= 2,
        };
        if !meaningful {
            continue;
        }
        let _ = writeln!(md, "## {}\n", def.title);
        let mut header = format!("| {} |", def.row_header);
        let mut rule = String::from("|---|");
        for t in tasks {
            let _ = write!(header, " {} | paper |", task_title(t));
            rule += "---|---|";
        }
        header += " Mean | paper |";
        rule += "---|---|";
        let _ = writeln!(md, "{header}\n{rule}");
        let mut chart = Chart {
            id: def.id.into(),
            title: def.title.into(),
            rows: Vec::new(),
            tasks: tasks.iter().map(|t| task_title(t).to_string()).collect(),
            ours: Vec::new(),
            paper: Vec::new(),
        };
        for (label, cell) in &def.rows {
            let mut line = format!("| {label} |");
            let (mut ours_row, mut paper_row) = (Vec::new(), Vec::new());
            let (mut means, mut paper_means) = (Vec::new(), Vec::new());
            for t in tasks {
                let rs: Vec<&EvalResult> = results
                    .get(&(t.clone(), *cell))
                    .map(|v| v.iter().collect())
                    .unwrap_or_default();
                let stat = Stat::of(&rs);
                let paper = paper_success(cell, t);
                let _ = write!(
                    line,
                    " {} | {} |",
                    stat.as_ref().map(pct).unwrap_or_else(|| "–".into()),
                    paper_str(paper)
                );
                if let Some(s) = &stat {
                    means.push(s.mean);
                }
                if let Some(p) = paper {
                    paper_means.push(p.mean);
                }
                ours_row.push(stat.map(|s| (s.mean * 100.0, s.std * 100.0)));
                paper_row.push(paper.map(|p| (p.mean, p.std)));
                csv.push(CsvRow {
                    table: def.id.into(),
                    row: label.clone(),
                    task: t.clone(),
                    quantity: "success".into(),
                    mean: stat.map(|s| s.mean * 100.0),
                    std: stat.map(|s| s.std * 100.0),
                    runs: stat.map(|s| s.runs).unwrap_or(0),
                    ci_low: stat.map(|s| s.ci95[0] * 100.0),
                    ci_high: stat.map(|s| s.ci95[1] * 100.0),
                    paper_mean: paper.map(|p| p.mean),
                    paper_std: paper.map(|p| p.std),
                });
            }
            let mean = (means.len() == tasks.len())
                .then(|| means.iter().sum::<f64>() / means.len() as f64);
            let paper_mean = (paper_means.len() == tasks.len())
                .then(|| paper_means.iter().sum::<f64>() / paper_means.len() as f64);
            let _ = writeln!(
                line,
                " {} | {} |",
                mean.map(|m| format!("{:.1}", m * 100.0))
                    .unwrap_or_else(|| "–".into()),
                paper_mean
                    .map(|m| format!("{m:.1}"))
                    .unwrap_or_else(|| "–".into())
            );
            md += &line;
            csv.push(CsvRow {
                table: def.id.into(),
                row: label.clone(),
                task: "mean".into(),
                quantity: "success".into(),
                mean: mean.map(|m| m * 100.0),
                std: None,
                runs: 0,
                ci_low: None,
                ci_high: None,
                paper_mean,
                paper_std: None,
            });
            chart.rows.push(label.clone());
            chart.ours.push(ours_row);
            chart.paper.push(paper_row);
        }
        md += "\n";
        charts.push(chart);
    }
    attention_table(plan, &results, &mut md, &mut csv)?;
    Ok(Report {
        markdown: md,
        csv,
        charts,
        evals_done: (done, total),
    })
}

/// Table A: the flat-decoder cells' attention on their rollouts at the first training seed, mean ± std
/// over the evaluation seeds, with the success rate of the cell (all seeds).
fn attention_table(
    plan: &Plan,
    results: &BTreeMap<(String, Cell), Vec<EvalResult>>,
    md: &mut String,
    csv: &mut Vec<CsvRow>,
) -> Result<()> {
    let Some(&seed) = plan.spec.train_seeds.first() else {
        return Ok(());
    };
    let mut flat = Vec::new();
    for name in ["NoEnc+FDec", "FEnc+FDec"] {
        let c = Cell {
            modality: Modality::WFE,
            interface: Interface::parse(name)?,
        };
        if plan.spec.cells()?.contains(&c) {
            flat.push((name, c));
        }
    }
    if flat.is_empty() || !plan.spec.eval.attention {
        return Ok(());
    }
    let _ = writeln!(
        md,
        "## Table A: flat-decoder cross-attention on rollouts (training seed {seed}, mean ± std over the evaluation seeds)\n\n| Task | Policy | SR | paper | FE mass | paper | Wrist mass | paper | Prop. mass | paper | Prop. win rate | paper |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    let names = ["fe_mass", "wrist_mass", "proprio_mass", "proprio_win_rate"];
    for t in &plan.spec.tasks {
        for (name, cell) in &flat {
            let all: Vec<&EvalResult> = results
                .get(&(t.clone(), *cell))
                .map(|v| v.iter().collect())
                .unwrap_or_default();
            let sr = Stat::of(&all);
            let paper_sr = paper_success(cell, t);
            let att: Vec<[f64; 4]> = all
                .iter()
                .filter(|r| r.train_seed == seed)
                .filter_map(|r| r.attention)
                .collect();
            let paper = paper_attention(name, t);
            let mut line = format!(
                "| {} | {name} | {} | {} |",
                task_title(t),
                sr.map(|s| format!("{:.1} ± {:.1}", s.mean * 100.0, s.std * 100.0))
                    .unwrap_or_else(|| "–".into()),
                paper_str(paper_sr)
            );
            for (q, qname) in names.iter().enumerate() {
                let v: Vec<f64> = att.iter().map(|a| a[q] * 100.0).collect();
                let (m, s) = mean_std(&v);
                let p = paper.map(|p| p[q]);
                let _ = write!(
                    line,
                    " {} | {} |",
                    if v.is_empty() {
                        "–".into()
                    } else {
                        format!("{m:.1} ± {s:.1}")
                    },
                    paper_str(p)
                );
                csv.push(CsvRow {
                    table: "tableA".into(),
                    row: (*name).into(),
                    task: t.clone(),
                    quantity: (*qname).into(),
                    mean: (!v.is_empty()).then_some(m),
                    std: (!v.is_empty()).then_some(s),
                    runs: v.len(),
                    ci_low: None,
                    ci_high: None,
                    paper_mean: p.map(|p| p.mean),
                    paper_std: p.map(|p| p.std),
                });
            }
            let _ = writeln!(md, "{line}");
        }
    }
    md.push('\n');
    Ok(())
}

/// The CSV text of the report's rows.
pub fn csv_text(rows: &[CsvRow]) -> String {
    let f = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_default();
    let mut s = String::from(
        "table,row,task,quantity,mean_pct,std_pct,runs,ci95_low_pct,ci95_high_pct,paper_mean_pct,paper_std_pct\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{}",
            r.table,
            r.row,
            r.task,
            r.quantity,
            f(r.mean),
            f(r.std),
            r.runs,
            f(r.ci_low),
            f(r.ci_high),
            f(r.paper_mean),
            f(r.paper_std)
        );
    }
    s
}
