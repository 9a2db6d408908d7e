//! Cluster scripts for a plan: one Slurm array job per stage, chained with `afterok`, each array task
//! running `fingereye experiment run EXP --job $SLURM_ARRAY_TASK_ID` on a shared filesystem; and one
//! Kubernetes Indexed Job per stage, whose pods take their stage-local index from
//! `JOB_COMPLETION_INDEX`.

use std::path::{Path, PathBuf};

use serde_json::json;

use crate::error::Result;
use crate::plan::{Plan, Stage};
use crate::store::write_atomic;

/// Slurm settings of the generated scripts.
#[derive(Debug, Clone)]
pub struct SlurmOptions {
    /// The `fingereye` binary as the compute nodes see it.
    pub program: PathBuf,
    /// Partition (`--partition`), or the cluster's default.
    pub partition: Option<String>,
    /// GPUs per training and evaluation task (`--gpus-per-task`); 0 for none.
    pub gpus_per_job: usize,
    /// CPUs per task (`--cpus-per-task`).
    pub cpus_per_task: usize,
    /// Memory per task (`--mem`, e.g. `16G`), or the cluster's default.
    pub mem: Option<String>,
    /// Wall-time limit per task (`--time`, e.g. `24:00:00`), or the partition's.
    pub time: Option<String>,
    /// Array tasks of one stage running at once (`%N`), or no limit.
    pub max_parallel: Option<usize>,
    /// Extra `#SBATCH` lines, verbatim (e.g. `--account=lab`).
    pub extra: Vec<String>,
}

fn quote(s: &str) -> String {
    if s.chars()
        .all(|c| c.is_ascii_alphanumeric() || "/._-+=:,@%".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// Writes `EXP/slurm/<k>-<stage>.sbatch` for every stage with jobs and `EXP/slurm/submit.sh`, which
/// submits them in order, each after the previous one succeeded, and records the job ids in
/// `EXP/slurm/submitted`. `exp` should be absolute (the compute nodes see the same path). Returns the
/// files written.
pub fn write_slurm(plan: &Plan, exp: &Path, opts: &SlurmOptions) -> Result<Vec<PathBuf>> {
    let dir = exp.join("slurm");
    let mut files = Vec::new();
    let mut submit = String::from(
        "#!/usr/bin/env bash\n\
         # Submits the experiment's stages as Slurm array jobs, each after the previous stage succeeded.\n\
         set -euo pipefail\n\
         cd \"$(dirname \"$0\")\"\n\
         dep=()\n\
         ids=()\n",
    );
    let exp_s = exp.display().to_string();
    for (k, stage) in Stage::ALL.into_iter().enumerate() {
        let jobs = plan.stage_jobs(stage);
        let (Some(first), Some(last)) = (jobs.first(), jobs.last()) else {
            continue;
        };
        let mut s = String::from("#!/usr/bin/env bash\n");
        s += &format!("#SBATCH --job-name={}-{}\n", plan.spec.name, stage.name());
        let limit = opts
            .max_parallel
            .map(|n| format!("%{n}"))
            .unwrap_or_default();
        s += &format!("#SBATCH --array={}-{}{limit}\n", first.id, last.id);
        s += &format!(
            "#SBATCH --output={}/logs/slurm-{}-%A_%a.log\n",
            quote(&exp_s),
            stage.name()
        );
        s += &format!("#SBATCH --cpus-per-task={}\n", opts.cpus_per_task.max(1));
        if let Some(p) = &opts.partition {
            s += &format!("#SBATCH --partition={p}\n");
        }
        if opts.gpus_per_job > 0 && matches!(stage, Stage::Train | Stage::Eval) {
            s += &format!("#SBATCH --gpus-per-task={}\n", opts.gpus_per_job);
        }
        if let Some(m) = &opts.mem {
            s += &format!("#SBATCH --mem={m}\n");
        }
        if let Some(t) = &opts.time {
            s += &format!("#SBATCH --time={t}\n");
        }
        for e in &opts.extra {
            s += &format!("#SBATCH {e}\n");
        }
        s += &format!(
            "# Stage {}: {} job(s), ids {}..={} of {}/plan.json.\nset -euo pipefail\nexec {} experiment run {} --job \"$SLURM_ARRAY_TASK_ID\"\n",
            stage.name(),
            jobs.len(),
            first.id,
            last.id,
            exp_s,
            quote(&opts.program.display().to_string()),
            quote(&exp_s)
        );
        let name = format!("{k}-{}.sbatch", stage.name());
        let path = dir.join(&name);
        write_atomic(&path, s.as_bytes())?;
        files.push(path);
        submit += &format!(
            "id=$(sbatch --parsable \"${{dep[@]}}\" {name})\nid=${{id%%;*}}\nids+=(\"$id\")\ndep=(--dependency=afterok:$id)\necho \"{}: $id\"\n",
            stage.name()
        );
    }
    submit += "printf '%s\\n' \"${ids[@]}\" > submitted\n";
    let path = dir.join("submit.sh");
    write_atomic(&path, submit.as_bytes())?;
    set_executable(&path)?;
    files.push(path);
    Ok(files)
}

fn set_executable(path: &Path) -> Result<()> {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755))
        .map_err(crate::error::io(path))
}

/// Kubernetes settings of the generated manifests.
#[derive(Debug, Clone)]
pub struct KubeOptions {
    /// Container image with the `fingereye` binary on its PATH.
    pub image: String,
    /// PersistentVolumeClaim holding the experiment folder (mounted at `mount`).
    pub claim: String,
    /// Where the experiment folder is mounted in the pods.
    pub mount: String,
    /// Pods of one stage running at once.
    pub parallelism: usize,
    /// GPUs per training and evaluation pod (`nvidia.com/gpu`); 0 for none.
    pub gpus_per_job: usize,
}

/// One Indexed Job manifest (JSON, which `kubectl apply -f` reads) per stage with jobs, as
/// `(file name, manifest)`: `completions` is the stage's job count and each pod runs
/// `fingereye experiment run MOUNT --stage STAGE`, which reads `JOB_COMPLETION_INDEX`. Apply them in
/// file order, each after the previous one completed (`kubectl wait --for=condition=complete`).
pub fn kubernetes_manifests(plan: &Plan, opts: &KubeOptions) -> Vec<(String, serde_json::Value)> {
    let mut out = Vec::new();
    for (k, stage) in Stage::ALL.into_iter().enumerate() {
        let n = plan.stage_jobs(stage).len();
        if n == 0 {
            continue;
        }
        let mut resources = json!({});
        if opts.gpus_per_job > 0 && matches!(stage, Stage::Train | Stage::Eval) {
            resources = json!({ "limits": { "nvidia.com/gpu": opts.gpus_per_job } });
        }
        let name = format!(
            "{}-{}",
            plan.spec.name.to_ascii_lowercase().replace('_', "-"),
            stage.name()
        );
        let manifest = json!({
            "apiVersion": "batch/v1",
            "kind": "Job",
            "metadata": { "name": name, "labels": { "app": "fingereye-experiment", "stage": stage.name() } },
            "spec": {
                "completionMode": "Indexed",
                "completions": n,
                "parallelism": opts.parallelism.clamp(1, n),
                "backoffLimitPerIndex": 1,
                "template": {
                    "spec": {
                        "restartPolicy": "Never",
                        "containers": [{
                            "name": "job",
                            "image": opts.image,
                            "command": ["fingereye", "experiment", "run", opts.mount, "--stage", stage.name()],
                            "resources": resources,
                            "volumeMounts": [{ "name": "experiment", "mountPath": opts.mount }]
                        }],
                        "volumes": [{ "name": "experiment", "persistentVolumeClaim": { "claimName": opts.claim } }]
                    }
                }
            }
        });
        out.push((format!("{k}-{}.json", stage.name()), manifest));
    }
    out
}
