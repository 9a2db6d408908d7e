//! The planner (job counts per stage for every shipped spec, dependencies, contiguous stages), the job
//! store (idempotent marks, killed jobs, partial outputs), the cluster scripts and the report's
//! statistics against known answers.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use fingereye_experiment::cluster::{kubernetes_manifests, write_slurm, KubeOptions, SlurmOptions};
use fingereye_experiment::report::{self, wilson, EvalResult, Stat};
use fingereye_experiment::store::{status, EndMark};
use fingereye_experiment::{JobState, Plan, Spec, Stage, Store};

fn shipped(name: &str) -> Spec {
    let path = Path::new(
        &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
    )
    .join("../../experiments")
    .join(format!("{name}.toml"));
    Spec::load(&path).unwrap_or_else(|e| panic!("{}: {e:?}", path.display()))
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("experiment-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    dir
}

fn counts(plan: &Plan) -> [usize; 4] {
    Stage::ALL.map(|s| plan.stage_jobs(s).len())
}

#[test]
fn shipped_specs_expand_to_the_expected_job_counts() {
    // paper: 3 tasks; cells = 5 modalities with GEnc+GDec + 4 more interfaces on W+FE = 9;
    // 3 training seeds; 3 evaluation seeds.
    let paper = Plan::new(&shipped("paper")).expect("paper plan");
    assert_eq!(counts(&paper), [3, 3, 3 * 9 * 3, 3 * 9 * 3 * 3]);
    // smoke: coin; W, W+FE, W+T + NoEnc+FDec (GEnc+GDec is W+FE's) = 4 cells; 2 × 1 seeds.
    let smoke = Plan::new(&shipped("smoke")).expect("smoke plan");
    assert_eq!(counts(&smoke), [1, 1, 4 * 2, 4 * 2]);
    // laptop: the paper's matrix shape.
    let laptop_spec = shipped("laptop");
    let laptop = Plan::new(&laptop_spec).expect("laptop plan");
    let cells = laptop_spec.cells().expect("cells").len();
    assert_eq!(
        cells, 9,
        "the laptop matrix has the paper's 9 cells per task"
    );
    let (t, s, e) = (
        laptop_spec.tasks.len(),
        laptop_spec.train_seeds.len(),
        laptop_spec.eval_seeds.len(),
    );
    assert_eq!(counts(&laptop), [t, t, t * cells * s, t * cells * s * e]);
}

#[test]
fn every_job_depends_on_the_right_earlier_job() {
    let plan = Plan::new(&shipped("paper")).expect("plan");
    let names: BTreeSet<&str> = plan.jobs.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names.len(), plan.jobs.len(), "job names are unique");
    for (i, j) in plan.jobs.iter().enumerate() {
        assert_eq!(j.id, i);
        if i > 0 {
            assert!(
                plan.jobs[i - 1].stage <= j.stage,
                "stages are contiguous and in order"
            );
        }
        let deps: Vec<_> = j.deps.iter().map(|&d| &plan.jobs[d]).collect();
        match j.stage {
            Stage::Collect => assert!(deps.is_empty()),
            Stage::Cache => {
                assert_eq!(deps.len(), 1);
                assert_eq!(deps[0].stage, Stage::Collect);
                assert_eq!(deps[0].task, j.task);
            }
            Stage::Train => {
                assert_eq!(deps.len(), 1);
                assert_eq!(deps[0].stage, Stage::Cache);
                assert_eq!(deps[0].task, j.task);
            }
            Stage::Eval => {
                assert_eq!(deps.len(), 1);
                let d = deps[0];
                assert_eq!(d.stage, Stage::Train);
                assert_eq!(
                    (&d.task, &d.modality, &d.interface, d.train_seed),
                    (&j.task, &j.modality, &j.interface, j.train_seed)
                );
            }
        }
    }
    // Interfaces other than the size-matching reference are matched to it; flat decoders record attention.
    for j in plan.stage_jobs(Stage::Train) {
        let matched = j.argv.iter().any(|a| a == "--match-params");
        assert_eq!(
            matched,
            j.interface.as_deref() != Some("GEnc+GDec"),
            "{}",
            j.name
        );
    }
    for j in plan.stage_jobs(Stage::Eval) {
        let att = j.argv.iter().any(|a| a == "--attention");
        assert_eq!(
            att,
            j.interface.as_deref().is_some_and(|i| i.ends_with("FDec")),
            "{}",
            j.name
        );
    }
    // The collection records what the cells read: W+T's tactile maps, W+FE+P's sensed ΔL.
    for j in plan.stage_jobs(Stage::Collect) {
        assert!(j.argv.iter().any(|a| a == "--tactile"));
        assert!(j.argv.iter().any(|a| a == "--sensing"));
    }
}

#[test]
fn a_local_run_tries_later_stages_and_table_one_rows_first() {
    let plan = Plan::new(&shipped("laptop")).expect("plan");
    let order = plan.local_order();
    let mut sorted = order.clone();
    sorted.sort_unstable();
    assert_eq!(
        sorted,
        (0..plan.jobs.len()).collect::<Vec<_>>(),
        "every job once"
    );
    let jobs: Vec<_> = order.iter().map(|&id| &plan.jobs[id]).collect();
    let interface_only =
        |j: &fingereye_experiment::Job| j.interface.as_deref().is_some_and(|i| i != "GEnc+GDec");
    for w in jobs.windows(2) {
        assert!(
            w[0].stage >= w[1].stage,
            "{} before {}",
            w[0].name,
            w[1].name
        );
        if w[0].stage == w[1].stage {
            assert!(
                (interface_only(w[0]), w[0].id) < (interface_only(w[1]), w[1].id),
                "{} before {}",
                w[0].name,
                w[1].name
            );
        }
    }
    // The first training tried is a Table 1 row of the first task, the first of Table 2 comes after all
    // 5 modalities × 3 tasks × 3 seeds.
    let trains: Vec<_> = jobs.iter().filter(|j| j.stage == Stage::Train).collect();
    assert_eq!(trains[0].name, "train/coin/w_genc-gdec/s42");
    assert_eq!(
        trains.iter().position(|j| interface_only(j)),
        Some(5 * 3 * 3)
    );
}

#[test]
fn bad_specs_are_refused_with_the_field_named() {
    let base = std::fs::read_to_string(
        Path::new(
            &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
        )
        .join("../../experiments/smoke.toml"),
    )
    .expect("smoke spec");
    for (from, to, needle) in [
        (r#"tasks = ["coin"]"#, r#"tasks = ["cup"]"#, "unknown task"),
        (r#""W+T""#, r#""W+X""#, "unknown modality"),
        (r#""NoEnc+FDec""#, r#""Deep+FDec""#, "unknown variant"),
        (
            "train_seeds = [1, 2]",
            "train_seeds = [1, 1]",
            "appears twice",
        ),
        ("eval_seeds = [1]", "eval_seeds = []", "eval_seeds is empty"),
        (
            "demos = { coin = 2 }",
            "demos = { nut = 2 }",
            "not in tasks",
        ),
        ("episodes = 2", "episodes = 0", "eval.episodes"),
        (r#"name = "smoke""#, r#"name = "smoke test""#, "name"),
    ] {
        assert!(base.contains(from), "{from}");
        let text = base.replace(from, to);
        let e = Spec::from_toml(&text).expect_err(to);
        let msg = format!("{e}");
        assert!(msg.contains(needle), "{to}: {msg}");
    }
    let e = Spec::from_toml(&format!("{base}\nsurprise = 1\n")).expect_err("unknown field");
    assert!(format!("{e:?}").contains("surprise"), "{e:?}");
}

#[test]
fn a_plan_folder_refuses_a_different_spec() {
    let dir = scratch("refuse");
    let plan = Plan::new(&shipped("smoke")).expect("plan");
    plan.write(&dir).expect("first write");
    plan.write(&dir).expect("the same plan again is fine");
    assert_eq!(Plan::load(&dir).expect("load"), plan);
    let mut other = shipped("smoke");
    other.train_seeds = vec![7];
    let e = Plan::new(&other)
        .expect("plan")
        .write(&dir)
        .expect_err("a different plan");
    assert!(format!("{e}").contains("different plan"), "{e}");
}

#[test]
fn marks_make_jobs_idempotent_and_a_killed_job_rerunnable() {
    let dir = scratch("store");
    let plan = Plan::new(&shipped("smoke")).expect("plan");
    plan.write(&dir).expect("write");
    let store = Store::new(&dir);
    let collect = &plan.jobs[0];
    let cache = &plan.jobs[1];
    assert_eq!(
        store.state(&plan, collect).expect("state"),
        JobState::Waiting { ready: true }
    );
    assert_eq!(
        store.state(&plan, cache).expect("state"),
        JobState::Waiting { ready: false }
    );

    // A killed run: its start mark names a process that is gone, its partial output is half there.
    store.begin(collect).expect("begin");
    let partial = dir.join(&collect.publish[0].partial);
    std::fs::create_dir_all(partial.join("data")).expect("half-written output");
    let mark = dir.join("state").join("collect__coin.running");
    let text = std::fs::read_to_string(&mark).expect("start mark");
    let dead = text.replace(
        &format!("\"pid\": {}", std::process::id()),
        "\"pid\": 4194303",
    );
    std::fs::write(&mark, dead).expect("rewrite mark");
    let st = store.state(&plan, collect).expect("state");
    assert!(
        matches!(st, JobState::Running(_)) && st.is_stale(),
        "{st:?}"
    );
    let s = status(&plan, &store).expect("status");
    assert_eq!(s[0].1.stale, 1);

    // The rerun removes the half-written output before the command starts.
    store.begin(collect).expect("begin again");
    assert!(
        !partial.exists(),
        "the partial output of the killed run is gone"
    );
    // The command writes its output; end publishes it and marks the job done.
    std::fs::create_dir_all(&partial).expect("output");
    std::fs::write(partial.join("x"), b"1").expect("output file");
    store.end(collect, 1.5, None).expect("end");
    let published = dir.join(&collect.publish[0].published);
    assert!(published.join("x").is_file() && !partial.exists());
    assert!(
        matches!(store.state(&plan, collect).expect("state"), JobState::Done(EndMark { wall_s, .. }) if wall_s == 1.5)
    );
    assert_eq!(
        store.state(&plan, cache).expect("state"),
        JobState::Waiting { ready: true }
    );

    // Done needs the published output too: a removed dataset makes the job runnable again.
    std::fs::remove_dir_all(&published).expect("remove");
    assert!(!store.is_done(collect).expect("is_done"));

    // A failed command leaves a failure mark and no output.
    store.begin(cache).expect("begin");
    store.end(cache, 0.1, Some("boom".into())).expect("end");
    assert!(
        matches!(store.state(&plan, cache).expect("state"), JobState::Failed(EndMark { error: Some(ref e), .. }) if e == "boom")
    );
    // A command that claims success without writing its output fails.
    store.begin(collect).expect("begin");
    store.end(collect, 0.1, None).expect("end");
    assert!(matches!(
        store.state(&plan, collect).expect("state"),
        JobState::Failed(_)
    ));
}

#[test]
fn slurm_scripts_chain_one_array_per_stage_and_kubernetes_jobs_cover_each_stage() {
    let dir = scratch("cluster");
    let plan = Plan::new(&shipped("paper")).expect("plan");
    let files = write_slurm(
        &plan,
        &dir,
        &SlurmOptions {
            program: PathBuf::from("/opt/fingereye/bin/fingereye"),
            partition: Some("gpu".into()),
            gpus_per_job: 1,
            cpus_per_task: 8,
            mem: Some("32G".into()),
            time: None,
            max_parallel: Some(16),
            extra: vec!["--account=lab".into()],
        },
    )
    .expect("slurm");
    assert_eq!(files.len(), 5, "{files:?}");
    for (k, stage) in Stage::ALL.into_iter().enumerate() {
        let jobs = plan.stage_jobs(stage);
        let text = std::fs::read_to_string(dir.join(format!("slurm/{k}-{}.sbatch", stage.name())))
            .expect("sbatch file");
        let range = format!(
            "#SBATCH --array={}-{}%16\n",
            jobs[0].id,
            jobs[jobs.len() - 1].id
        );
        assert!(text.contains(&range), "{text}");
        assert!(text.contains("--job \"$SLURM_ARRAY_TASK_ID\""));
        assert!(text.contains("#SBATCH --account=lab"));
        assert_eq!(
            text.contains("--gpus-per-task=1"),
            matches!(stage, Stage::Train | Stage::Eval)
        );
    }
    let submit = std::fs::read_to_string(dir.join("slurm/submit.sh")).expect("submit");
    assert_eq!(submit.matches("sbatch --parsable").count(), 4);
    assert_eq!(submit.matches("dep=(--dependency=afterok:$id)").count(), 4);

    let manifests = kubernetes_manifests(
        &plan,
        &KubeOptions {
            image: "fingereye:latest".into(),
            claim: "exp".into(),
            mount: "/experiment".into(),
            parallelism: 8,
            gpus_per_job: 1,
        },
    );
    assert_eq!(manifests.len(), 4);
    for ((name, m), stage) in manifests.iter().zip(Stage::ALL) {
        let text = serde_json::to_string(m).expect("encode");
        let back: serde_json::Value = serde_json::from_str(&text).expect("parses back");
        assert!(name.ends_with(&format!("{}.json", stage.name())));
        assert_eq!(back["spec"]["completionMode"], "Indexed");
        assert_eq!(
            back["spec"]["completions"].as_u64(),
            Some(plan.stage_jobs(stage).len() as u64)
        );
        let cmd = &back["spec"]["template"]["spec"]["containers"][0]["command"];
        assert_eq!(cmd[4], "--stage");
        assert_eq!(cmd[5], stage.name());
    }
}

#[test]
fn statistics_match_their_textbook_values() {
    // Wilson 95 % interval of 3 successes in 4 trials: 0.3006–0.9544.
    let [lo, hi] = wilson(3, 4);
    assert!(
        (lo - 0.3006).abs() < 1e-4 && (hi - 0.9544).abs() < 1e-4,
        "{lo} {hi}"
    );
    let [lo, hi] = wilson(0, 4);
    assert!(lo == 0.0 && (hi - 0.4899).abs() < 1e-4, "{hi}");
    let r = |s, n| EvalResult {
        train_seed: 1,
        eval_seed: 1,
        successes: s,
        episodes: n,
        attention: None,
    };
    let (a, b) = (r(1, 2), r(2, 2));
    let s: Stat = Stat::of(&[&a, &b]).expect("stat");
    assert!((s.mean - 0.75).abs() < 1e-12);
    assert!(
        (s.std - 0.5f64.sqrt() / 2.0).abs() < 1e-12,
        "sample std of 0.5 and 1.0"
    );
    assert_eq!((s.successes, s.episodes, s.runs), (3, 4, 2));
    assert!(Stat::of(&[]).is_none());
}

#[test]
fn the_report_reads_finished_evaluations_into_the_paper_layout() {
    let dir = scratch("report");
    let plan = Plan::new(&shipped("smoke")).expect("plan");
    plan.write(&dir).expect("write");
    let store = Store::new(&dir);
    // Every evaluation of W+FE GEnc+GDec: training seed 1 wins 2 of 2, seed 2 wins 1 of 2; the flat
    // decoder's seed-1 run has attention 50 / 20 / 30 %, proprio winning 10 %.
    for j in plan.stage_jobs(Stage::Eval) {
        let (successes, attention) = match (
            j.modality.as_deref(),
            j.interface.as_deref(),
            j.train_seed,
        ) {
            (Some("W+FE"), Some("GEnc+GDec"), Some(1)) => (2, None),
            (Some("W+FE"), Some("GEnc+GDec"), Some(2)) => (1, None),
            (Some("W+FE"), Some("NoEnc+FDec"), _) => (
                0,
                Some(
                    serde_json::json!({"groups": ["fe", "wrist", "proprio"], "flat": {"mass": [0.5, 0.2, 0.3]}, "proprio_win_rate": 0.1}),
                ),
            ),
            _ => (0, None),
        };
        store.begin(j).expect("begin");
        for p in &j.publish {
            let mut v = serde_json::json!({"task": "coin", "episodes": 2, "successes": successes});
            if let Some(a) = &attention {
                v["attention"] = a.clone();
            }
            std::fs::write(dir.join(&p.partial), v.to_string()).expect("summary");
        }
        store.end(j, 1.0, None).expect("end");
    }
    let r = report::build(&plan, &store).expect("report");
    assert_eq!(r.evals_done, (8, 8));
    let row = r
        .csv
        .iter()
        .find(|c| c.table == "table1" && c.row == "W+FE" && c.task == "coin")
        .expect("W+FE row");
    assert_eq!(row.mean, Some(75.0));
    assert!((row.std.expect("std") - 35.355).abs() < 1e-2);
    assert_eq!(row.paper_mean, Some(65.6));
    assert!((row.ci_low.expect("ci") - 30.06).abs() < 1e-2);
    assert!(
        r.markdown
            .contains("| W+FE | 75.0 ± 35.4 [30–95] | 65.6 ± 4.8 |"),
        "{}",
        r.markdown
    );
    let fe = r
        .csv
        .iter()
        .find(|c| c.table == "tableA" && c.quantity == "fe_mass")
        .expect("Table A");
    assert_eq!((fe.mean, fe.paper_mean), (Some(50.0), Some(51.6)));
    assert!(
        r.markdown.contains("## Table 2"),
        "W+T is in the smoke spec"
    );
    assert!(!r.markdown.contains("## Plate pose"), "W+FE+P is not");
}

#[test]
fn the_shipped_kubernetes_example_is_what_kube_writes_for_the_smoke_plan() {
    let plan = Plan::new(&shipped("smoke")).expect("plan");
    let manifests = kubernetes_manifests(
        &plan,
        &KubeOptions {
            image: "fingereye:0.1.0".into(),
            claim: "fingereye-experiments".into(),
            mount: "/experiment".into(),
            parallelism: 8,
            gpus_per_job: 0,
        },
    );
    let dir = Path::new(
        &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
    )
    .join("../../experiments/kubernetes");
    for (name, m) in manifests {
        let text =
            std::fs::read_to_string(dir.join(&name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let shipped: serde_json::Value = serde_json::from_str(&text).expect("JSON");
        assert_eq!(
            shipped, m,
            "{name} differs from `experiment kube` output; regenerate it"
        );
    }
}
