//! Job state on disk: a job is done when its done mark exists (written atomically after its outputs
//! were published); a start mark records who runs it; a failure mark its exit status. Everything is
//! written to a temporary file and renamed, so a killed job never leaves a mark or an output a rerun
//! would trust.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{io, ExperimentError, Result};
use crate::plan::{Job, Plan, Stage};

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(bytes).map_err(io(&tmp))?;
    f.sync_all().map_err(io(&tmp))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Who started a job, and when.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StartMark {
    /// Host name.
    pub host: String,
    /// Process id on that host.
    pub pid: u32,
    /// Start, seconds since the Unix epoch.
    pub started_unix: f64,
}

/// How a finished job ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EndMark {
    /// Host name.
    pub host: String,
    /// Wall time of the job, s.
    pub wall_s: f64,
    /// End, seconds since the Unix epoch.
    pub ended_unix: f64,
    /// The error, for a failed job.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// A job's state.
#[derive(Debug, Clone, PartialEq)]
pub enum JobState {
    /// Finished successfully; its outputs are published.
    Done(EndMark),
    /// Started and not ended (or killed: see [`JobState::is_stale`]).
    Running(StartMark),
    /// Ended with an error; a rerun starts it over.
    Failed(EndMark),
    /// Not started; `ready` when every dependency is done.
    Waiting {
        /// Whether its dependencies are done.
        ready: bool,
    },
}

impl JobState {
    /// A running mark of a process on this host that no longer exists (killed before it could end).
    pub fn is_stale(&self) -> bool {
        match self {
            JobState::Running(m) => m.host == hostname() && !pid_alive(m.pid),
            _ => false,
        }
    }
}

/// This machine's host name (`/proc/sys/kernel/hostname`, or `HOSTNAME`).
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}

fn pid_alive(pid: u32) -> bool {
    // A zombie has no work left; count it as gone.
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => !stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

fn now_unix() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// The marks of one experiment folder.
pub struct Store {
    exp: PathBuf,
}

impl Store {
    /// The store of experiment folder `exp`.
    pub fn new(exp: &Path) -> Self {
        Self {
            exp: exp.to_path_buf(),
        }
    }

    /// The experiment folder.
    pub fn root(&self) -> &Path {
        &self.exp
    }

    fn mark(&self, job: &Job, ext: &str) -> PathBuf {
        self.exp
            .join("state")
            .join(format!("{}.{ext}", job.name.replace('/', "__")))
    }

    /// The log file of a job run by `experiment run --all`.
    pub fn log_path(&self, job: &Job) -> PathBuf {
        self.exp
            .join("logs")
            .join(format!("{}.log", job.name.replace('/', "__")))
    }

    fn read<T: for<'de> Deserialize<'de>>(&self, path: &Path) -> Result<Option<T>> {
        match std::fs::read_to_string(path) {
            Ok(t) => serde_json::from_str(&t)
                .map(Some)
                .map_err(|source| ExperimentError::Json {
                    path: path.to_path_buf(),
                    source,
                }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(io(path)(e)),
        }
    }

    fn write<T: Serialize>(&self, path: &Path, v: &T) -> Result<()> {
        let json = serde_json::to_string_pretty(v).map_err(|source| ExperimentError::Json {
            path: path.to_path_buf(),
            source,
        })?;
        write_atomic(path, json.as_bytes())
    }

    /// Whether job `job` is done (its done mark and every published output exist).
    pub fn is_done(&self, job: &Job) -> Result<bool> {
        Ok(matches!(self.own_state(job)?, Some(JobState::Done(_))))
    }

    /// The job's own marks, ignoring dependencies (None: never started).
    fn own_state(&self, job: &Job) -> Result<Option<JobState>> {
        if let Some(m) = self.read::<EndMark>(&self.mark(job, "done"))? {
            if job
                .publish
                .iter()
                .all(|p| self.exp.join(&p.published).exists())
            {
                return Ok(Some(JobState::Done(m)));
            }
        }
        if let Some(m) = self.read::<EndMark>(&self.mark(job, "failed"))? {
            return Ok(Some(JobState::Failed(m)));
        }
        if let Some(m) = self.read::<StartMark>(&self.mark(job, "running"))? {
            return Ok(Some(JobState::Running(m)));
        }
        Ok(None)
    }

    /// The state of `job` of `plan`.
    pub fn state(&self, plan: &Plan, job: &Job) -> Result<JobState> {
        if let Some(s) = self.own_state(job)? {
            return Ok(s);
        }
        let mut ready = true;
        for &d in &job.deps {
            ready &= self.is_done(plan.job(d)?)?;
        }
        Ok(JobState::Waiting { ready })
    }

    /// Before a job's command runs: removes the partial outputs a killed run left, creates its
    /// folders, and writes its start mark (clearing an old failure).
    pub fn begin(&self, job: &Job) -> Result<()> {
        for p in &job.publish {
            let partial = self.exp.join(&p.partial);
            if partial.is_dir() {
                std::fs::remove_dir_all(&partial).map_err(io(&partial))?;
            } else if partial.exists() {
                std::fs::remove_file(&partial).map_err(io(&partial))?;
            }
        }
        for d in &job.dirs {
            let d = self.exp.join(d);
            std::fs::create_dir_all(&d).map_err(io(&d))?;
        }
        let failed = self.mark(job, "failed");
        if failed.exists() {
            std::fs::remove_file(&failed).map_err(io(&failed))?;
        }
        self.write(
            &self.mark(job, "running"),
            &StartMark {
                host: hostname(),
                pid: std::process::id(),
                started_unix: now_unix(),
            },
        )
    }

    /// After a job's command ended: on success publishes its outputs (renames, in order) and writes the
    /// done mark; on failure writes the failure mark. The start mark is removed either way.
    pub fn end(&self, job: &Job, wall_s: f64, error: Option<String>) -> Result<()> {
        let ok = error.is_none();
        if ok {
            for p in &job.publish {
                let (from, to) = (self.exp.join(&p.partial), self.exp.join(&p.published));
                if !from.exists() {
                    return self.end(
                        job,
                        wall_s,
                        Some(format!("the command did not write {}", p.partial)),
                    );
                }
                if to.is_dir() {
                    std::fs::remove_dir_all(&to).map_err(io(&to))?;
                }
                std::fs::rename(&from, &to).map_err(io(&to))?;
            }
        }
        let mark = EndMark {
            host: hostname(),
            wall_s,
            ended_unix: now_unix(),
            error,
        };
        self.write(&self.mark(job, if ok { "done" } else { "failed" }), &mark)?;
        let running = self.mark(job, "running");
        if running.exists() {
            std::fs::remove_file(&running).map_err(io(&running))?;
        }
        Ok(())
    }
}

/// Counts of one stage's jobs by state.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StageStatus {
    /// Jobs in the stage.
    pub total: usize,
    /// Done.
    pub done: usize,
    /// Running now.
    pub running: usize,
    /// Started here and killed before they ended (rerun them).
    pub stale: usize,
    /// Failed.
    pub failed: usize,
    /// Not started, dependencies done.
    pub ready: usize,
    /// Not started, waiting for dependencies.
    pub waiting: usize,
    /// Wall time of the done jobs, s.
    pub wall_s: f64,
}

/// Per stage, in order.
pub fn status(plan: &Plan, store: &Store) -> Result<Vec<(Stage, StageStatus)>> {
    let mut out = Vec::new();
    for stage in Stage::ALL {
        let mut s = StageStatus::default();
        for job in plan.stage_jobs(stage) {
            s.total += 1;
            match store.state(plan, job)? {
                JobState::Done(m) => {
                    s.done += 1;
                    s.wall_s += m.wall_s;
                }
                st @ JobState::Running(_) if st.is_stale() => s.stale += 1,
                JobState::Running(_) => s.running += 1,
                JobState::Failed(_) => s.failed += 1,
                JobState::Waiting { ready: true } => s.ready += 1,
                JobState::Waiting { ready: false } => s.waiting += 1,
            }
        }
        out.push((stage, s));
    }
    Ok(out)
}
