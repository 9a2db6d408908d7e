//! `fingereye experiment`: the paper's simulation matrix from one spec: `plan` (with `--dry-run`), `run`
//! (one job, or every ready job locally), `slurm` and `kube` (cluster scripts over the same plan),
//! `status` and `report` (the paper's tables, CSV and bar charts).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use fingereye_experiment::cluster::{kubernetes_manifests, write_slurm, KubeOptions, SlurmOptions};
use fingereye_experiment::plan::{dataset_path, Stage};
use fingereye_experiment::store::{status, write_atomic};
use fingereye_experiment::{report, Job, JobState, Plan, Spec, Store};
use fingereye_policy::config::parse_variant;
use fingereye_policy::task_preset;

/// Arguments of `fingereye experiment`.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// What to do.
    #[command(subcommand)]
    pub action: ExperimentAction,
}

/// The `experiment` subcommands.
#[derive(Debug, Subcommand)]
pub enum ExperimentAction {
    /// Expand a spec into a job list with dependencies in a new experiment folder.
    Plan(PlanArgs),
    /// Run one job (`--job I`, or the index Slurm / Kubernetes give), or every ready job (`--all`).
    Run(RunArgs),
    /// Write Slurm array jobs (one per stage, chained with afterok) and a submit script.
    Slurm(SlurmArgs),
    /// Write Kubernetes Indexed Job manifests (one per stage).
    Kube(KubeArgs),
    /// Done / running / failed / waiting jobs per stage.
    Status(StatusArgs),
    /// The paper's tables from the finished evaluations: markdown, CSV and bar charts.
    Report(ReportArgs),
}

/// Arguments of `experiment plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The spec (e.g. `experiments/laptop.toml`).
    #[arg(long, value_name = "SPEC.toml")]
    pub spec: PathBuf,
    /// The experiment folder (created; an existing one must hold the same plan).
    #[arg(long, value_name = "EXP", required_unless_present = "dry_run")]
    pub out: Option<PathBuf>,
    /// Print per cell the token groups, the parameter count and the optimiser steps; write nothing.
    #[arg(long)]
    pub dry_run: bool,
}

/// Arguments of `experiment run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The experiment folder.
    pub exp: PathBuf,
    /// Job index: global, or within `--stage` (default: `SLURM_ARRAY_TASK_ID`, or with `--stage`
    /// `JOB_COMPLETION_INDEX`).
    #[arg(long, conflicts_with = "all")]
    pub job: Option<usize>,
    /// Count `--job` (or `JOB_COMPLETION_INDEX`) within this stage: collect, cache, train or eval.
    #[arg(long, conflicts_with = "all")]
    pub stage: Option<String>,
    /// Run every job whose dependencies are done, until none is left (failed jobs are retried once per
    /// invocation).
    #[arg(long)]
    pub all: bool,
    /// With --all: jobs run at once.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub jobs: u64,
}

/// Arguments of `experiment slurm`.
#[derive(Debug, Args)]
pub struct SlurmArgs {
    /// The experiment folder (on a filesystem the compute nodes share).
    pub exp: PathBuf,
    /// Partition.
    #[arg(long)]
    pub partition: Option<String>,
    /// GPUs per training and evaluation task.
    #[arg(long, default_value_t = 0)]
    pub gpus_per_job: usize,
    /// CPUs per task.
    #[arg(long, default_value_t = 2)]
    pub cpus_per_task: usize,
    /// Memory per task, e.g. 16G.
    #[arg(long)]
    pub mem: Option<String>,
    /// Wall-time limit per task, e.g. 24:00:00.
    #[arg(long)]
    pub time: Option<String>,
    /// Array tasks of one stage running at once.
    #[arg(long)]
    pub max_parallel: Option<usize>,
    /// The `fingereye` binary as the nodes see it (default: this one).
    #[arg(long)]
    pub program: Option<PathBuf>,
    /// Extra `#SBATCH` option, verbatim (repeatable), e.g. `--account=lab`.
    #[arg(long = "sbatch", value_name = "OPTION", allow_hyphen_values = true)]
    pub extra: Vec<String>,
    /// Submit right away (runs the submit script).
    #[arg(long)]
    pub submit: bool,
}

/// Arguments of `experiment kube`.
#[derive(Debug, Args)]
pub struct KubeArgs {
    /// The experiment folder (its manifests go to EXP/kubernetes/).
    pub exp: PathBuf,
    /// Container image with `fingereye` on its PATH.
    #[arg(long)]
    pub image: String,
    /// PersistentVolumeClaim holding the experiment folder.
    #[arg(long, default_value = "fingereye-experiments")]
    pub claim: String,
    /// Mount path of the experiment folder in the pods.
    #[arg(long, default_value = "/experiment")]
    pub mount: String,
    /// Pods of one stage at once.
    #[arg(long, default_value_t = 8)]
    pub parallelism: usize,
    /// GPUs per training and evaluation pod.
    #[arg(long, default_value_t = 0)]
    pub gpus_per_job: usize,
}

/// Arguments of `experiment status`.
#[derive(Debug, Args)]
pub struct StatusArgs {
    /// The experiment folder.
    pub exp: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `experiment report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// The experiment folder.
    pub exp: PathBuf,
    /// Output folder (default: EXP/report).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Runs `fingereye experiment`.
pub fn run(args: &ExperimentArgs) -> Result<ExitCode> {
    match &args.action {
        ExperimentAction::Plan(a) => plan(a),
        ExperimentAction::Run(a) => run_jobs(a),
        ExperimentAction::Slurm(a) => slurm(a),
        ExperimentAction::Kube(a) => kube(a),
        ExperimentAction::Status(a) => print_status(a),
        ExperimentAction::Report(a) => write_report(a),
    }
}

/// Frames per demonstration of the expert, for the dry run's step estimate before anything is collected
/// (measured: `sim collect` of 50 demonstrations per task, no appearance randomisation).
fn nominal_frames_per_demo(task: &str) -> usize {
    match task {
        "coin" => 82,
        "nut" => 120,
        "peg" => 110,
        _ => 100,
    }
}

fn plan(args: &PlanArgs) -> Result<ExitCode> {
    let spec = Spec::load(&args.spec)?;
    let plan = Plan::new(&spec)?;
    if args.dry_run {
        return dry_run(&plan, args.out.as_deref());
    }
    let exp = args.out.as_deref().context("--out EXP is required")?;
    plan.write(exp)?;
    outln!(
        "planned {:?} in {}: {} jobs",
        spec.name,
        exp.display(),
        plan.jobs.len()
    );
    for stage in Stage::ALL {
        let jobs = plan.stage_jobs(stage);
        if let (Some(a), Some(b)) = (jobs.first(), jobs.last()) {
            outln!(
                "  {:<8} {:>4} job(s), ids {}..={}",
                stage.name(),
                jobs.len(),
                a.id,
                b.id
            );
        }
    }
    outln!(
        "next: `fingereye experiment run {0} --all` here, or `fingereye experiment slurm {0}` for a cluster",
        exp.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Prints per task and cell the token groups, the token count, the parameter count and the steps.
fn dry_run(plan: &Plan, exp: Option<&Path>) -> Result<ExitCode> {
    let spec = &plan.spec;
    let (sensing, tactile) = (spec.needs_sensing()?, spec.needs_tactile()?);
    outln!(
        "{}: {} jobs ({} collect, {} cache, {} train, {} eval)",
        spec.name,
        plan.jobs.len(),
        plan.stage_jobs(Stage::Collect).len(),
        plan.stage_jobs(Stage::Cache).len(),
        plan.stage_jobs(Stage::Train).len(),
        plan.stage_jobs(Stage::Eval).len()
    );
    for task in &spec.tasks {
        let ds_spec = twin_dataset_spec(task, sensing, tactile)?;
        let demos = spec.demos(task)?;
        let collected = exp
            .map(|e| e.join(dataset_path(task)))
            .filter(|p| p.join("meta").is_dir())
            .map(|p| fingereye_data::Dataset::open_read_only(&p))
            .transpose()?;
        let (windows, exact) = match &collected {
            Some(ds) => (ds.num_frames() as usize, true),
            None => (demos * nominal_frames_per_demo(task), false),
        };
        outln!(
            "\n{task}: {demos} demonstrations, {}{windows} training windows",
            if exact { "" } else { "≈" }
        );
        for cell in spec.cells()? {
            let mut c = task_preset(&spec.train.preset, task, cell.modality, &ds_spec)?;
            (c.model.encoder, c.model.decoder) = parse_variant(&cell.interface.name())?;
            if let Some(m) = &spec.train.match_params {
                if *m != cell.interface.name() {
                    c.match_params = Some(m.clone());
                }
            }
            let c = c.resolve_match_params()?;
            let steps = match (spec.train.steps, spec.train.epochs.or(c.train.epochs)) {
                (Some(s), _) => format!("{s} steps"),
                (None, Some(e)) => format!(
                    "{e} epochs = {}{} steps",
                    if exact { "" } else { "≈" },
                    c.train.steps_for_epochs(e, windows)
                ),
                (None, None) => format!("{} steps", c.train.steps),
            };
            let groups = c
                .groups
                .iter()
                .map(|g| format!("{} {}", g.name, g.num_tokens()))
                .collect::<Vec<_>>()
                .join(", ");
            outln!(
                "  {:<18} {:>2} tokens ({groups}); {} parameters; {steps} at batch {}; T_p/T_a {}/{}",
                format!("{} {}", cell.modality, cell.interface.name()),
                c.num_tokens(),
                c.param_count(),
                c.train.batch_size,
                c.model.horizon,
                c.model.n_action_steps
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The dataset spec `sim collect` would write for `task` with these recording options.
fn twin_dataset_spec(
    task_name: &str,
    sensing: bool,
    tactile: bool,
) -> Result<fingereye_data::DatasetSpec> {
    use fingereye_episode::env::Env;
    let task = crate::cmd::sim::task(task_name)?;
    let scene = fingereye_sim::build_scene(task.as_ref(), crate::cmd::sim::hand(None)?)?;
    let mut twin = fingereye_episode::twin::TwinConfig::new(1);
    twin.cameras = true;
    twin.sensing = sensing;
    twin.tactile = tactile;
    let env = fingereye_episode::twin::TwinEnv::new(task.as_ref(), &scene, twin)?;
    Ok(env.dataset_spec())
}

/// The index a cluster gives this task: `SLURM_ARRAY_TASK_ID`, or `JOB_COMPLETION_INDEX`.
fn index_from_env(stage: bool) -> Result<usize> {
    let names: &[&str] = if stage {
        &["JOB_COMPLETION_INDEX", "SLURM_ARRAY_TASK_ID"]
    } else {
        &["SLURM_ARRAY_TASK_ID", "JOB_COMPLETION_INDEX"]
    };
    for n in names {
        if let Ok(v) = std::env::var(n) {
            return v
                .trim()
                .parse()
                .with_context(|| format!("{n}={v:?} is not a job index"));
        }
    }
    bail!(
        "give --job I or --all (no SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX in the environment)"
    )
}

fn run_jobs(args: &RunArgs) -> Result<ExitCode> {
    let plan = Plan::load(&args.exp)?;
    let store = Store::new(&args.exp);
    if args.all {
        return run_all(&plan, &store, &args.exp, args.jobs as usize);
    }
    let job = match &args.stage {
        Some(s) => {
            let stage = Stage::parse(s)?;
            let i = match args.job {
                Some(i) => i,
                None => index_from_env(true)?,
            };
            let jobs = plan.stage_jobs(stage);
            jobs.get(i).with_context(|| {
                format!(
                    "stage {} has jobs 0 to {} (asked for {i})",
                    stage.name(),
                    jobs.len().saturating_sub(1)
                )
            })?
        }
        None => {
            let i = match args.job {
                Some(i) => i,
                None => index_from_env(false)?,
            };
            plan.job(i)?
        }
    };
    run_one(&plan, &store, &args.exp, job)
}

/// Runs one job in this process: skipped when done, refused when its dependencies are not done or a live
/// process on this host runs it.
fn run_one(plan: &Plan, store: &Store, exp: &Path, job: &Job) -> Result<ExitCode> {
    match store.state(plan, job)? {
        JobState::Done(_) => {
            outln!("{} (job {}): done already", job.name, job.id);
            return Ok(ExitCode::SUCCESS);
        }
        JobState::Waiting { ready: false } => {
            let waiting: Vec<String> = job
                .deps
                .iter()
                .filter_map(|&d| plan.job(d).ok())
                .filter(|d| !store.is_done(d).unwrap_or(false))
                .map(|d| d.name.clone())
                .collect();
            bail!("{} waits for {}", job.name, waiting.join(", "));
        }
        st @ JobState::Running(_) if !st.is_stale() => {
            if let JobState::Running(m) = st {
                bail!(
                    "{} is running already (pid {} on {})",
                    job.name,
                    m.pid,
                    m.host
                );
            }
        }
        _ => {}
    }
    store.begin(job)?;
    eprintln!(
        "experiment: job {} {}: fingereye {}",
        job.id,
        job.name,
        job.argv.join(" ")
    );
    let t = Instant::now();
    let cwd = std::env::current_dir().context("reading the working directory")?;
    std::env::set_current_dir(exp).with_context(|| format!("entering {}", exp.display()))?;
    let outcome = execute(&job.argv);
    std::env::set_current_dir(&cwd).with_context(|| format!("returning to {}", cwd.display()))?;
    let wall = t.elapsed().as_secs_f64();
    let error = match &outcome {
        Ok(code) if *code == ExitCode::SUCCESS => None,
        Ok(_) => Some("the command exited with a non-zero status".to_string()),
        Err(e) => Some(crate::error_line(e)),
    };
    store.end(job, wall, error.clone())?;
    match error {
        None => {
            outln!("{} (job {}): done in {wall:.1} s", job.name, job.id);
            Ok(ExitCode::SUCCESS)
        }
        Some(e) => {
            eprintln!(
                "{} (job {}): failed after {wall:.1} s: {e}",
                job.name, job.id
            );
            Ok(ExitCode::from(1))
        }
    }
}

/// Parses a job's arguments as a `fingereye` command line and runs it here.
fn execute(argv: &[String]) -> Result<ExitCode> {
    use clap::Parser;
    let cli = crate::cli::Cli::try_parse_from(
        std::iter::once("fingereye".to_string()).chain(argv.iter().cloned()),
    )
    .context("the job's command line does not parse (was the plan written by another version?)")?;
    crate::cmd::run(cli)
}

/// Runs every ready job, `parallel` at a time and in [`Plan::local_order`], each as a child
/// `fingereye experiment run EXP --job I` with its output in `EXP/logs/`, until no job can start.
fn run_all(plan: &Plan, store: &Store, exp: &Path, parallel: usize) -> Result<ExitCode> {
    let program = std::env::current_exe().context("locating this binary")?;
    let logs = exp.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let order = plan.local_order();
    let mut running: Vec<(usize, std::process::Child, Instant)> = Vec::new();
    let mut tried = std::collections::BTreeSet::new();
    let (mut ran, mut failed) = (0usize, 0usize);
    let t0 = Instant::now();
    loop {
        while running.len() < parallel {
            let mut next = None;
            for job in order.iter().map(|&id| &plan.jobs[id]) {
                if tried.contains(&job.id) || running.iter().any(|(id, _, _)| *id == job.id) {
                    continue;
                }
                let st = store.state(plan, job)?;
                let startable = match &st {
                    JobState::Waiting { ready } => *ready,
                    JobState::Failed(_) => job_deps_done(plan, store, job)?,
                    JobState::Running(_) => st.is_stale(),
                    JobState::Done(_) => false,
                };
                if startable {
                    next = Some(job);
                    break;
                }
            }
            let Some(job) = next else { break };
            tried.insert(job.id);
            let log_path = store.log_path(job);
            let log = std::fs::File::create(&log_path)
                .with_context(|| format!("creating {}", log_path.display()))?;
            let err = log
                .try_clone()
                .with_context(|| format!("opening {}", log_path.display()))?;
            let child = std::process::Command::new(&program)
                .args(["experiment", "run"])
                .arg(exp)
                .args(["--job", &job.id.to_string()])
                .stdin(std::process::Stdio::null())
                .stdout(log)
                .stderr(err)
                .spawn()
                .with_context(|| format!("starting job {}", job.name))?;
            outln!("start  {:>4} {}", job.id, job.name);
            running.push((job.id, child, Instant::now()));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
        let mut k = 0;
        while k < running.len() {
            let status = running[k].1.try_wait().context("waiting for a job")?;
            match status {
                None => k += 1,
                Some(st) => {
                    let (id, _, started) = running.swap_remove(k);
                    let job = plan.job(id)?;
                    ran += 1;
                    let secs = started.elapsed().as_secs_f64();
                    if st.success() {
                        outln!("done   {id:>4} {} ({secs:.0} s)", job.name);
                    } else {
                        failed += 1;
                        outln!(
                            "FAILED {id:>4} {} ({secs:.0} s; log {})",
                            job.name,
                            store.log_path(job).display()
                        );
                    }
                }
            }
        }
    }
    let left = plan
        .jobs
        .iter()
        .filter(|j| !store.is_done(j).unwrap_or(false))
        .count();
    outln!(
        "ran {ran} job(s) in {:.0} s, {failed} failed; {left} of {} not done",
        t0.elapsed().as_secs_f64(),
        plan.jobs.len()
    );
    Ok(if failed > 0 || left > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}

fn job_deps_done(plan: &Plan, store: &Store, job: &Job) -> Result<bool> {
    for &d in &job.deps {
        if !store.is_done(plan.job(d)?)? {
            return Ok(false);
        }
    }
    Ok(true)
}

fn absolute(p: &Path) -> Result<PathBuf> {
    std::fs::canonicalize(p).with_context(|| format!("resolving {}", p.display()))
}

fn slurm(args: &SlurmArgs) -> Result<ExitCode> {
    let plan = Plan::load(&args.exp)?;
    let exp = absolute(&args.exp)?;
    let program = match &args.program {
        Some(p) => p.clone(),
        None => std::env::current_exe().context("locating this binary")?,
    };
    std::fs::create_dir_all(exp.join("logs"))
        .with_context(|| format!("creating {}/logs", exp.display()))?;
    let files = write_slurm(
        &plan,
        &exp,
        &SlurmOptions {
            program,
            partition: args.partition.clone(),
            gpus_per_job: args.gpus_per_job,
            cpus_per_task: args.cpus_per_task,
            mem: args.mem.clone(),
            time: args.time.clone(),
            max_parallel: args.max_parallel,
            extra: args.extra.clone(),
        },
    )?;
    for f in &files {
        outln!("wrote {}", f.display());
    }
    let submit = exp.join("slurm/submit.sh");
    if args.submit {
        let st = std::process::Command::new("bash")
            .arg(&submit)
            .status()
            .with_context(|| format!("running {}", submit.display()))?;
        if !st.success() {
            bail!("{} failed ({st})", submit.display());
        }
    } else {
        outln!("submit with: bash {}", submit.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn kube(args: &KubeArgs) -> Result<ExitCode> {
    let plan = Plan::load(&args.exp)?;
    let dir = args.exp.join("kubernetes");
    let manifests = kubernetes_manifests(
        &plan,
        &KubeOptions {
            image: args.image.clone(),
            claim: args.claim.clone(),
            mount: args.mount.clone(),
            parallelism: args.parallelism,
            gpus_per_job: args.gpus_per_job,
        },
    );
    for (name, m) in manifests {
        let path = dir.join(name);
        let text = serde_json::to_string_pretty(&m).context("encoding a manifest")?;
        write_atomic(&path, text.as_bytes())?;
        outln!("wrote {}", path.display());
    }
    outln!("apply in order, each after the previous one completed: kubectl apply -f FILE && kubectl wait --for=condition=complete job/NAME --timeout=-1s");
    Ok(ExitCode::SUCCESS)
}

fn print_status(args: &StatusArgs) -> Result<ExitCode> {
    let plan = Plan::load(&args.exp)?;
    let store = Store::new(&args.exp);
    let st = status(&plan, &store)?;
    if args.json {
        let v: Vec<_> = st
            .iter()
            .map(|(s, c)| serde_json::json!({ "stage": s.name(), "status": c }))
            .collect();
        outln!(
            "{}",
            serde_json::to_string(&v).context("encoding the status")?
        );
        return Ok(ExitCode::SUCCESS);
    }
    outln!(
        "{} ({}): stage     jobs  done  running  failed  killed  ready  waiting  wall",
        plan.spec.name,
        args.exp.display()
    );
    for (s, c) in &st {
        outln!(
            "  {:<8} {:>5} {:>5} {:>8} {:>7} {:>7} {:>6} {:>8}  {:.0} s",
            s.name(),
            c.total,
            c.done,
            c.running,
            c.failed,
            c.stale,
            c.ready,
            c.waiting,
            c.wall_s
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn write_report(args: &ReportArgs) -> Result<ExitCode> {
    let plan = Plan::load(&args.exp)?;
    let store = Store::new(&args.exp);
    let r = report::build(&plan, &store)?;
    let out = args.out.clone().unwrap_or_else(|| args.exp.join("report"));
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    write_atomic(&out.join("tables.md"), r.markdown.as_bytes())?;
    write_atomic(&out.join("tables.csv"), report::csv_text(&r.csv).as_bytes())?;
    for chart in &r.charts {
        let path = out.join(format!("{}.png", chart.id));
        chart_png(chart, &path)?;
    }
    let timing = timing_text(&plan, &store)?;
    write_atomic(&out.join("timing.md"), timing.as_bytes())?;
    out!("{}", r.markdown);
    outln!(
        "evaluations done: {} of {}; wrote {} (tables.md, tables.csv, one PNG per table, timing.md)",
        r.evals_done.0,
        r.evals_done.1,
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Wall time per stage (kept out of tables.md so that two runs of one plan give identical tables).
fn timing_text(plan: &Plan, store: &Store) -> Result<String> {
    let st = status(plan, store)?;
    let mut s = format!(
        "# {}: time per stage\n\n| stage | jobs done | of | wall (sum over jobs) |\n|---|---|---|---|\n",
        plan.spec.name
    );
    let mut total = 0.0;
    for (stage, c) in &st {
        total += c.wall_s;
        s += &format!(
            "| {} | {} | {} | {:.0} s ({:.2} h) |\n",
            stage.name(),
            c.done,
            c.total,
            c.wall_s,
            c.wall_s / 3600.0
        );
    }
    s += &format!(
        "| all | | | {total:.0} s ({:.2} h) |\n\nsoftware: fingereye {}\n",
        total / 3600.0,
        env!("CARGO_PKG_VERSION")
    );
    Ok(s)
}

/// A grouped bar chart: per task, one bar per row (ours, with ±std error bars), the paper's value as a
/// hollow marker on each bar.
fn chart_png(chart: &report::Chart, path: &Path) -> Result<()> {
    use plotters::prelude::*;
    crate::plot::register_font()?;
    let (w, h) = (1000u32, 560u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let palette = [
        RGBColor(76, 114, 176),
        RGBColor(221, 132, 82),
        RGBColor(85, 168, 104),
        RGBColor(196, 78, 82),
        RGBColor(129, 114, 179),
        RGBColor(147, 120, 96),
    ];
    let n_rows = chart.rows.len().max(1);
    let n_tasks = chart.tasks.len().max(1);
    {
        let e = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing {}: {e}", path.display());
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut c = ChartBuilder::on(&root)
            .caption(&chart.title, (crate::plot::FONT, 20))
            .margin(14)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..n_tasks as f64, 0f64..100f64)
            .map_err(|x| e(&x))?;
        let tasks = chart.tasks.clone();
        c.configure_mesh()
            .disable_x_mesh()
            .x_labels(n_tasks * 2 + 1)
            .x_label_formatter(&|x| {
                let i = x.floor() as usize;
                if (x - i as f64 - 0.5).abs() < 1e-6 {
                    tasks.get(i).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_desc("success rate (%)")
            .label_style((crate::plot::FONT, 14))
            .draw()
            .map_err(|x| e(&x))?;
        let width = 0.8 / n_rows as f64;
        for (r, label) in chart.rows.iter().enumerate() {
            let color = palette[r % palette.len()];
            let mut first = true;
            for t in 0..chart.tasks.len() {
                let x0 = t as f64 + 0.1 + r as f64 * width;
                let x1 = x0 + width * 0.9;
                let xm = (x0 + x1) / 2.0;
                if let Some((m, s)) = chart.ours[r][t] {
                    let series = c
                        .draw_series(std::iter::once(Rectangle::new(
                            [(x0, 0.0), (x1, m)],
                            color.filled(),
                        )))
                        .map_err(|x| e(&x))?;
                    if first {
                        series.label(label.clone()).legend(move |(x, y)| {
                            Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled())
                        });
                        first = false;
                    }
                    c.draw_series(std::iter::once(PathElement::new(
                        vec![(xm, (m - s).max(0.0)), (xm, (m + s).min(100.0))],
                        BLACK.stroke_width(2),
                    )))
                    .map_err(|x| e(&x))?;
                }
                if let Some((pm, _)) = chart.paper[r][t] {
                    c.draw_series(std::iter::once(Circle::new(
                        (xm, pm),
                        5,
                        BLACK.stroke_width(2),
                    )))
                    .map_err(|x| e(&x))?;
                }
            }
        }
        c.configure_series_labels()
            .label_font((crate::plot::FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|x| e(&x))?;
        root.draw(&Text::new(
            "bars: ours (mean ± std over seeds); circles: the paper",
            (70, (h - 18) as i32),
            (crate::plot::FONT, 13),
        ))
        .map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).context("building the chart image")?;
    crate::plot::save_png(&img, path)
}
