//! `sim collect` and `sim eval` through the binary: a collection replayed from its own seeds
//! reproduces every recorded success, `sim eval --policy expert` gives `sim run`'s per-episode results,
//! and bad requests are refused with a message.

use serde_json::Value;

use crate::cli::{run, scratch, stderr, stdout};

fn lines(path: &std::path::Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .expect("the JSON lines file")
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect()
}

fn last_json(o: &std::process::Output) -> Value {
    let text = stdout(o);
    let line = text.lines().last().unwrap_or_default().to_owned();
    serde_json::from_str(&line).unwrap_or_else(|e| panic!("last line {line:?} is not JSON: {e}"))
}

#[test]
fn a_collection_replays_through_sim_eval_and_the_expert_matches_sim_run() {
    let dir = scratch("eval");
    let ds = dir.join("demos.zarr");
    let ds_s = ds.to_str().expect("utf-8 path");
    // With info logs on and stderr a pipe, as in `... 2> log`: log lines, and no colour codes in them.
    let o = crate::cli::fingereye()
        .args([
            "sim",
            "collect",
            "--task",
            "coin",
            "--episodes",
            "2",
            "--seed",
            "4",
            "--envs",
            "2",
            "--out",
            ds_s,
            "--json",
        ])
        .env("RUST_LOG", "info")
        .output()
        .expect("fingereye runs");
    assert!(o.status.success(), "collect: {}", stderr(&o));
    let log = stderr(&o);
    assert!(log.contains("INFO"), "no log lines: {log}");
    assert!(
        !log.contains('\u{1b}'),
        "escape codes in a piped log: {log:?}"
    );
    let collected = last_json(&o);
    assert_eq!(collected["kept"], 2);

    let out = dir.join("replay.jsonl");
    let o = run(&[
        "sim",
        "eval",
        "--replay",
        ds_s,
        "--task",
        "coin",
        "--out",
        out.to_str().expect("utf-8"),
        "--json",
    ]);
    assert!(o.status.success(), "replay: {}", stderr(&o));
    let s = last_json(&o);
    assert_eq!(s["episodes"], 2);
    assert_eq!(s["successes"], 2, "every recorded success comes back: {s}");
    assert_eq!(s["success_rate"], 1.0);
    let per = lines(&out);
    assert_eq!(per.len(), 2);
    let seeds: Vec<u64> = per
        .iter()
        .map(|e| e["seed"].as_u64().expect("seed"))
        .collect();
    let kept: Vec<u64> = collected["kept_seeds"]
        .as_array()
        .expect("kept seeds")
        .iter()
        .map(|v| v.as_u64().expect("seed"))
        .collect();
    assert_eq!(seeds, kept);

    // The expert through the loop against `sim run`, same task, seed and episode count.
    let run_out = dir.join("run.jsonl");
    let o = run(&[
        "sim",
        "run",
        "--task",
        "coin",
        "--episodes",
        "3",
        "--seed",
        "9",
        "--out",
        run_out.to_str().expect("utf-8"),
    ]);
    assert!(o.status.success(), "sim run: {}", stderr(&o));
    let eval_out = dir.join("expert.jsonl");
    let o = run(&[
        "sim",
        "eval",
        "--policy",
        "expert",
        "--task",
        "coin",
        "--episodes",
        "3",
        "--seed",
        "9",
        "--envs",
        "2",
        "--out",
        eval_out.to_str().expect("utf-8"),
        "--json",
    ]);
    assert!(o.status.success(), "sim eval: {}", stderr(&o));
    let (a, b) = (lines(&run_out), lines(&eval_out));
    assert_eq!(a.len(), 3);
    for (r, e) in a.iter().zip(&b) {
        assert_eq!(r["episode"]["seed"], e["seed"]);
        for k in [
            "success",
            "success_step",
            "steps",
            "final_progress",
            "max_progress",
        ] {
            assert_eq!(r[k], e[k], "{k} of seed {}", e["seed"]);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sim_eval_refuses_what_it_cannot_do() {
    let o = run(&["sim", "eval", "--task", "coin"]);
    assert!(!o.status.success(), "no actor must be refused");
    // (the arguments after `sim eval --task coin`, what the error must name)
    let cases: [(&[&str], &str); 3] = [
        (&["--policy", "dance"], "expert"),
        (&["--policy", "expert", "--attention"], "--checkpoint"),
        (&["--checkpoint", "/nonexistent/run"], "/nonexistent/run"),
    ];
    for (extra, named) in cases {
        let args: Vec<&str> = ["sim", "eval", "--task", "coin"]
            .into_iter()
            .chain(extra.iter().copied())
            .collect();
        let o = run(&args);
        assert!(!o.status.success(), "{args:?}");
        assert!(stderr(&o).contains(named), "{args:?}: {}", stderr(&o));
    }
}
