//! `fingereye experiment` end to end on the smoke spec: a local `run --all` completes the report; a second
//! `run --all` does nothing; a job killed with SIGKILL mid-run leaves nothing a rerun trusts and reruns to
//! the same per-episode results; the cluster indices (`SLURM_ARRAY_TASK_ID`, `JOB_COMPLETION_INDEX`) pick
//! the same jobs as `--job`.

use std::path::Path;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::cli::{fingereye, run, scratch, stderr, stdout};

fn smoke_spec() -> std::path::PathBuf {
    Path::new(
        &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
    )
    .join("../../experiments/smoke.toml")
}

/// Per-episode results without the latencies (wall-clock measurements).
fn episodes(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| {
            let mut v: Value = serde_json::from_str(l).expect("a JSON line");
            if let Some(o) = v.as_object_mut() {
                o.remove("mean_replan_latency_s");
            }
            v
        })
        .collect()
}

#[test]
fn the_smoke_matrix_runs_once_resumes_after_a_kill_and_reports() {
    let dir = scratch("experiment");
    let exp = dir.join("smoke");
    let exp_s = exp.to_str().expect("utf-8 path");
    let o = run(&[
        "experiment",
        "plan",
        "--spec",
        smoke_spec().to_str().expect("utf-8"),
        "--out",
        exp_s,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("18 jobs"), "{}", stdout(&o));

    // A job whose dependencies are not done is refused.
    let o = run(&["experiment", "run", exp_s, "--job", "5"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("waits for"), "{}", stderr(&o));

    let o = run(&["experiment", "run", exp_s, "--all", "--jobs", "2"]);
    assert!(o.status.success(), "{}\n{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("ran 18 job(s)"), "{}", stdout(&o));
    let o = run(&["experiment", "status", exp_s, "--json"]);
    let st: Value = serde_json::from_str(stdout(&o).trim()).expect("status JSON");
    for s in st.as_array().expect("stages") {
        assert_eq!(s["status"]["done"], s["status"]["total"], "{s}");
    }

    // Idempotent: nothing left to do, nothing rewritten.
    let plan: Value =
        serde_json::from_str(&std::fs::read_to_string(exp.join("plan.json")).expect("plan"))
            .expect("plan JSON");
    let eval = plan["jobs"]
        .as_array()
        .expect("jobs")
        .iter()
        .find(|j| j["stage"] == "eval" && j["interface"] == "NoEnc+FDec")
        .expect("an eval job")
        .clone();
    let id = eval["id"].as_u64().expect("id").to_string();
    let results = exp.join(eval["publish"][0]["published"].as_str().expect("path"));
    let summary = exp.join(eval["publish"][1]["published"].as_str().expect("path"));
    let before = episodes(&results);
    let summary_bytes = std::fs::read(&summary).expect("summary");
    let o = run(&["experiment", "run", exp_s, "--all"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("ran 0 job(s)"), "{}", stdout(&o));
    assert_eq!(std::fs::read(&summary).expect("summary"), summary_bytes);
    let o = run(&["experiment", "run", exp_s, "--job", &id]);
    assert!(stdout(&o).contains("done already"), "{}", stdout(&o));

    // Kill the evaluation mid-run: forget it was done, start it, SIGKILL it once it has begun.
    let name = eval["name"].as_str().expect("name").replace('/', "__");
    std::fs::remove_file(exp.join("state").join(format!("{name}.done"))).expect("done mark");
    std::fs::remove_file(&summary).expect("summary");
    std::fs::remove_file(&results).expect("results");
    let mut child = fingereye()
        .args(["experiment", "run", exp_s, "--job", &id])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start the job");
    let running = exp.join("state").join(format!("{name}.running"));
    let t0 = Instant::now();
    while !running.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the job never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(800));
    child.kill().expect("SIGKILL");
    child.wait().expect("reap");
    assert!(
        !summary.exists(),
        "a killed evaluation published no summary"
    );
    let o = run(&["experiment", "status", exp_s, "--json"]);
    let st: Value = serde_json::from_str(stdout(&o).trim()).expect("status JSON");
    assert_eq!(st[3]["status"]["stale"], 1, "{st}");
    let o = run(&["experiment", "report", exp_s]);
    assert!(
        stdout(&o).contains("Evaluations done: 7 of 8"),
        "{}",
        stdout(&o)
    );

    let o = run(&["experiment", "run", exp_s, "--all"]);
    assert!(o.status.success(), "{}\n{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("ran 1 job(s)"), "{}", stdout(&o));
    assert_eq!(
        episodes(&results),
        before,
        "the rerun gives the same episodes"
    );

    // The cluster indices name the same jobs: Slurm's global array index, Kubernetes' index in a stage.
    let o = fingereye()
        .args(["experiment", "run", exp_s])
        .env("SLURM_ARRAY_TASK_ID", &id)
        .output()
        .expect("run");
    assert!(
        stdout(&o).contains(&format!("(job {id}): done already")),
        "{}",
        stdout(&o)
    );
    let o = fingereye()
        .args(["experiment", "run", exp_s, "--stage", "cache"])
        .env("JOB_COMPLETION_INDEX", "0")
        .output()
        .expect("run");
    assert!(
        stdout(&o).contains("cache/coin (job 1): done already"),
        "{}",
        stdout(&o)
    );

    let o = run(&["experiment", "report", exp_s]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(exp.join("report/tables.md")).expect("tables.md");
    assert!(md.contains("Evaluations done: 8 of 8"), "{md}");
    for t in ["## Table 1", "## Table 2", "## Table 3", "## Table A"] {
        assert!(md.contains(t), "{t} missing:\n{md}");
    }
    for png in ["table1.png", "table2.png", "table3.png"] {
        assert!(exp.join("report").join(png).is_file(), "{png}");
    }
    let csv = std::fs::read_to_string(exp.join("report/tables.csv")).expect("tables.csv");
    assert!(
        csv.lines()
            .any(|l| l.starts_with("tableA,NoEnc+FDec,coin,fe_mass,")),
        "{csv}"
    );
}
