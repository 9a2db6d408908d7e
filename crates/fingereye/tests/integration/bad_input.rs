//! Bad input files at the command line: for every subcommand argument that names a file, a missing
//! file, an empty one, a directory, bytes of the wrong format and a truncated valid file each give one
//! `error:` line naming the file and exit status 2 (never a panic, never a run on silent garbage).

use std::path::{Path, PathBuf};
use std::process::Command;

/// A valid pinhole camera file (the tip camera's numbers).
const CAMERA: &str = "width = 640\nheight = 480\nfx = 190.0\nfy = 190.0\ncx = 319.5\ncy = 239.5\n\
                      distortion = [-0.15, 0.03, 0.0, 0.0, 0.0]\n";

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_fingereye"));
    c.env("RUST_LOG", "off");
    c
}

fn temp_dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("fingereye-badinput-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

/// The kinds of bad file, written under `dir` with `stem`; `valid` is a good file of the argument's
/// format, whose first half makes the truncated case.
fn bad_files(dir: &Path, stem: &str, valid: Option<&[u8]>) -> Vec<(&'static str, PathBuf)> {
    let mut v = Vec::new();
    v.push(("missing", dir.join(format!("{stem}-missing"))));
    let empty = dir.join(format!("{stem}-empty"));
    std::fs::write(&empty, b"").expect("write");
    v.push(("empty", empty));
    let d = dir.join(format!("{stem}-dir"));
    std::fs::create_dir_all(&d).expect("dir");
    v.push(("directory", d));
    let garbage = dir.join(format!("{stem}-garbage"));
    std::fs::write(&garbage, b"\x89PNG\r\n\x1a\n\x00\x00garbage = [\xff\xfe").expect("write");
    v.push(("wrong format", garbage));
    if let Some(valid) = valid {
        let t = dir.join(format!("{stem}-truncated"));
        std::fs::write(&t, &valid[..valid.len() / 2]).expect("write");
        v.push(("truncated", t));
    }
    v
}

/// What is tried, its arguments with `FILE` where the bad file goes, and a valid file of the format.
type Case<'a> = (&'a str, Vec<&'a str>, Option<&'a [u8]>);

#[test]
fn every_file_argument_refuses_bad_files_with_one_error_line_and_exit_2() {
    let dir = temp_dir();
    let root = Path::new(
        &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
    )
    .join("../..");
    let layout = bin().arg("layout").output().expect("layout runs").stdout;
    let rig = std::fs::read(root.join("crates/fingereye-hw/presets/rig-fake.toml")).expect("rig");
    let cams = std::fs::read(root.join("crates/fingereye-sim/presets/cameras.toml")).expect("cams");
    let pairs = dir.join("pairs.csv");
    let ok = bin()
        .args(["calibrate", "simulate", "--pairs-per-axis", "4", "--out"])
        .arg(&pairs)
        .output()
        .expect("simulate runs");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let pairs = std::fs::read(&pairs).expect("pairs");
    let layout_file = dir.join("layout.toml");
    std::fs::write(&layout_file, &layout).expect("write");
    let layout_s = layout_file.to_str().expect("utf-8");
    let cam_file = dir.join("camera.toml");
    std::fs::write(&cam_file, CAMERA).expect("write");
    let cam_s = cam_file.to_str().expect("utf-8");
    let out = dir.join("out");
    let out_s = out.to_str().expect("utf-8");
    // (what, arguments with FILE where the bad file goes, a valid file of the format).
    let cases: Vec<Case> = vec![
        (
            "layout --check",
            vec!["layout", "--check", "FILE"],
            Some(&layout),
        ),
        (
            "sense --layout",
            vec!["sense", "--camera", cam_s, "--layout", "FILE", "x.png"],
            Some(&layout),
        ),
        (
            "sense --camera",
            vec!["sense", "--camera", "FILE", "--layout", layout_s, "x.png"],
            Some(CAMERA.as_bytes()),
        ),
        (
            "calibrate fit --pairs",
            vec!["calibrate", "fit", "--pairs", "FILE", "--out", out_s],
            Some(&pairs),
        ),
        (
            "calibrate sensitivity --model",
            vec!["calibrate", "sensitivity", "--model", "FILE"],
            None,
        ),
        (
            "dataset validate",
            vec!["dataset", "validate", "FILE"],
            None,
        ),
        ("cache --dataset", vec!["cache", "--dataset", "FILE"], None),
        (
            "train --dataset",
            vec![
                "train",
                "--preset",
                "quick",
                "--dataset",
                "FILE",
                "--out",
                out_s,
            ],
            None,
        ),
        (
            "sim eval --checkpoint",
            vec![
                "sim",
                "eval",
                "--checkpoint",
                "FILE",
                "--task",
                "coin",
                "--episodes",
                "1",
            ],
            None,
        ),
        (
            "sim eval --replay",
            vec![
                "sim",
                "eval",
                "--replay",
                "FILE",
                "--task",
                "coin",
                "--episodes",
                "1",
            ],
            None,
        ),
        (
            "sim collect --cameras",
            vec![
                "sim",
                "collect",
                "--task",
                "coin",
                "--episodes",
                "1",
                "--cameras",
                "FILE",
                "--out",
                out_s,
            ],
            Some(&cams),
        ),
        (
            "record --config",
            vec![
                "record", "--config", "FILE", "--task", "coin", "--out", out_s,
            ],
            Some(&rig),
        ),
        (
            "deploy --config",
            vec!["deploy", "--checkpoint", "nope-run", "--config", "FILE"],
            Some(&rig),
        ),
        (
            "teleop leader --config",
            vec!["teleop", "leader", "--config", "FILE"],
            Some(&rig),
        ),
        (
            "sim run --plate",
            vec![
                "sim",
                "run",
                "--task",
                "coin",
                "--episodes",
                "1",
                "--plate",
                "FILE",
            ],
            None,
        ),
        ("dataset info", vec!["dataset", "info", "FILE"], None),
        ("dataset recover", vec!["dataset", "recover", "FILE"], None),
        (
            "experiment plan --spec",
            vec!["experiment", "plan", "--spec", "FILE", "--out", out_s],
            None,
        ),
        (
            "experiment status",
            vec!["experiment", "status", "FILE"],
            None,
        ),
        (
            "experiment report",
            vec!["experiment", "report", "FILE"],
            None,
        ),
        (
            "dataset export",
            vec!["dataset", "export", "--out", out_s, "FILE"],
            None,
        ),
        (
            "diagnose --checkpoint",
            vec!["diagnose", "--checkpoint", "FILE", "--dataset", "nope.zarr"],
            None,
        ),
    ];
    let mut failures = Vec::new();
    let mut tried = 0;
    for (i, (what, args, valid)) in cases.iter().enumerate() {
        for (kind, file) in bad_files(&dir, &format!("case{i}"), *valid) {
            let file_s = file.to_str().expect("utf-8");
            let args: Vec<&str> = args
                .iter()
                .map(|a| if *a == "FILE" { file_s } else { a })
                .collect();
            let o = bin().args(&args).output().expect("the binary runs");
            tried += 1;
            let stderr = String::from_utf8_lossy(&o.stderr);
            let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
            let name = file
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or_default();
            let good = o.status.code() == Some(2)
                && lines.len() == 1
                && lines[0].starts_with("error: ")
                && lines[0].contains(name);
            if !good {
                failures.push(format!(
                    "{what} with a {kind} file: exit {:?}, stderr {:?}",
                    o.status.code(),
                    stderr
                ));
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(tried >= 50, "{tried} cases");
    assert!(
        failures.is_empty(),
        "{} of {tried} cases:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn a_source_tree_without_the_default_backbone_is_named_with_the_fix() {
    // FINGEREYE_SOURCE names the tree (as for a binary installed outside it); here one without assets/.
    let dir = std::env::temp_dir().join(format!("fingereye-notree-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let o = bin()
        .args(["bench", "cache"])
        .env("FINGEREYE_SOURCE", &dir)
        .output()
        .expect("the binary runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    let want = dir.join("assets/backbone/efficientnet_lite0_256x192.toml");
    assert!(
        stderr.contains(&format!(
            "the default backbone {} is not there",
            want.display()
        )) && stderr.contains("set FINGEREYE_SOURCE"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
