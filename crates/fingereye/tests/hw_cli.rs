//! The real-rig commands through the binary on the built-in fake rig (`[fake]` in the rig file):
//! `record` two episodes → `dataset validate` → `cache` → `train --preset quick` → `deploy` with the
//! recorded rollout validated; `teleop leader` answering the authors' request; `sense --live`; and the
//! stop signals: during a recording, a grasp and a serving leader, with what the fake follower saw last.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;
use std::time::Duration;

/// Each test drives the fake rig in real time (10 Hz ticks, 30 fps cameras, 5 ms arm reports): side by
/// side on a 2-core machine they starve each other's deadlines, so they take turns.
static ONE_RIG_AT_A_TIME: Mutex<()> = Mutex::new(());

fn take_turn() -> std::sync::MutexGuard<'static, ()> {
    ONE_RIG_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn fake_rig() -> PathBuf {
    Path::new(
        &std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR for tests"),
    )
    .join("../fingereye-hw/presets/rig-fake.toml")
}

fn run(args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_fingereye"))
        .args(args)
        .output()
        .expect("the fingereye binary runs");
    assert!(
        o.status.success(),
        "fingereye {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// A loopback ZeroMQ endpoint on a free port (bound, read, released).
fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port");
    format!("tcp://127.0.0.1:{port}")
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fingereye-hwcli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

#[test]
fn record_train_and_deploy_on_the_fake_rig() {
    let _turn = take_turn();
    let dir = temp_dir("pipeline");
    let rig = fake_rig();
    let rig = rig.to_str().expect("utf-8 path");
    let ds = dir.join("rec.zarr");
    let ds_s = ds.to_str().expect("utf-8");
    let o = run(&[
        "record",
        "--config",
        rig,
        "--task",
        "coin",
        "--out",
        ds_s,
        "--episodes",
        "2",
        "--episode-s",
        "2",
        "--json",
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    let summary: serde_json::Value =
        serde_json::from_str(text.lines().last().unwrap_or_default()).expect("JSON summary");
    assert_eq!(
        summary["episodes"].as_array().map(Vec::len),
        Some(2),
        "{text}"
    );
    assert!(summary["jitter"]["n"].as_u64().unwrap_or(0) > 0);
    assert!(summary["ended_by"].is_null());
    let report = fingereye_data::validate(&ds);
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(report.episodes, 2);
    // Two 2 s episodes at 10 Hz are 40 ticks (41 with a tick at both ends of one). Taking turns, the
    // recorder keeps nearly all of them; 90 % is the floor, and more than 42 would mean the loop ran
    // faster than its clock.
    assert!(
        (36..=42).contains(&report.frames),
        "{} frames recorded of 40 ticks",
        report.frames
    );
    let v = run(&["dataset", "validate", ds_s]);
    assert!(String::from_utf8_lossy(&v.stdout).contains("valid"));

    run(&["cache", "--dataset", ds_s]);
    let runp = dir.join("run");
    let run_s = runp.to_str().expect("utf-8");
    run(&[
        "train",
        "--preset",
        "quick",
        "--dataset",
        ds_s,
        "--out",
        run_s,
        "--steps",
        "10",
    ]);
    let rollout = dir.join("rollout.zarr");
    let o = run(&[
        "deploy",
        "--checkpoint",
        run_s,
        "--config",
        rig,
        "--seconds",
        "2",
        "--record",
        rollout.to_str().expect("utf-8"),
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("predictions"), "{text}");
    let report = fingereye_data::validate(&rollout);
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(report.episodes, 1);
    // 2 s at 10 Hz are 20 ticks; replanning overruns the tick on this CPU now and then (README:
    // `deploy`), so 80 % is the floor.
    assert!(
        (16..=21).contains(&report.frames),
        "{} frames of 20 ticks: {text}",
        report.frames
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn teleop_leader_answers_the_authors_request_and_live_sensing_reports() {
    let _turn = take_turn();
    let endpoint = free_endpoint();
    let rig = fake_rig();
    let mut leader = Command::new(env!("CARGO_BIN_EXE_fingereye"))
        .args([
            "teleop",
            "leader",
            "--config",
            rig.to_str().expect("utf-8"),
            "--bind",
            &endpoint,
            "--seconds",
            "6",
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("leader starts");
    let ctx = zmq::Context::new();
    let req = ctx.socket(zmq::REQ).expect("socket");
    req.set_rcvtimeo(5000).expect("timeout");
    req.connect(&endpoint).expect("connect");
    std::thread::sleep(Duration::from_millis(300));
    req.send(r#"{"command": "get_leap_joint_values"}"#, 0)
        .expect("send");
    let reply = req.recv_string(0).expect("reply").expect("utf-8");
    let v: serde_json::Value = serde_json::from_str(&reply).expect("JSON");
    assert_eq!(v["angles"].as_array().map(Vec::len), Some(16), "{reply}");
    let status = leader.wait().expect("leader exits");
    assert!(status.success());

    let o = run(&[
        "sense",
        "--live",
        "--config",
        rig.to_str().expect("utf-8"),
        "--seconds",
        "2",
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("index: frame") && text.contains("thumb: frame"),
        "{text}"
    );
    assert!(text.contains("latency median"), "{text}");
}

#[test]
fn sigterm_sigint_and_sighup_during_a_recording_save_the_episode_and_leave_the_fake_rig_safe() {
    let _turn = take_turn();
    // What a service manager (TERM), a terminal's Ctrl-C (INT) and a closed terminal (HUP) send.
    for (signal, code) in [("TERM", 143), ("INT", 130), ("HUP", 129)] {
        signal_during_a_recording(signal, code);
    }
}

/// What a signalled run left: its exit code and both outputs.
struct Signalled {
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

/// Runs `fingereye ARGS`, waits (up to two minutes) for a line containing `cue` on stdout or stderr,
/// then `delay`, then sends SIG`signal`, and collects what the process left.
fn signal_after(args: &[&str], cue: &'static str, delay: Duration, signal: &str) -> Signalled {
    use std::io::{BufRead, BufReader, Read};
    let mut child = Command::new(env!("CARGO_BIN_EXE_fingereye"))
        .args(args)
        .env("RUST_LOG", "fingereye_episode=info")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("the fingereye binary runs");
    let (cue_tx, cue_rx) = std::sync::mpsc::channel();
    let readers: Vec<_> = [
        Box::new(child.stdout.take().expect("stdout")) as Box<dyn Read + Send>,
        Box::new(child.stderr.take().expect("stderr")),
    ]
    .into_iter()
    .map(|pipe| {
        let tx = cue_tx.clone();
        std::thread::spawn(move || {
            let mut all = String::new();
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                if line.contains(cue) {
                    let _ = tx.send(());
                }
                all.push_str(&line);
                all.push('\n');
            }
            all
        })
    })
    .collect();
    let cued = cue_rx.recv_timeout(Duration::from_secs(120));
    std::thread::sleep(delay);
    let killed = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .expect("kill runs");
    let status = child.wait().expect("the process exits");
    let mut outs = readers.into_iter().map(|r| r.join().expect("reader"));
    let (stdout, stderr) = (
        outs.next().unwrap_or_default(),
        outs.next().unwrap_or_default(),
    );
    assert!(cued.is_ok(), "never saw {cue:?}:\n{stdout}\n{stderr}");
    assert!(killed.success());
    Signalled {
        code: status.code(),
        stdout,
        stderr,
    }
}

/// The fake follower's report at exit: the arm stopped by its controller (SET_STATE stop) and the hand
/// holding with torque on every servo.
fn assert_follower_left_safe(stdout: &str) {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("fake follower at exit: "))
        .unwrap_or_else(|| panic!("no follower report:\n{stdout}"));
    let stops: usize = line
        .split("arm: ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(stops >= 1, "the arm was not stopped: {line}");
    assert!(line.contains("last request SET_STATE (stop)"), "{line}");
    assert!(
        line.contains("torque on 16 of 16"),
        "the hand was not held: {line}"
    );
}

/// Records on the fake rig, sends SIG`signal` a second into the episode, and checks the exit code
/// (128 + the signal), the committed episode and what the fake arm and hand received last.
fn signal_during_a_recording(signal: &str, code: i32) {
    let name = format!("SIG{signal}");
    let dir = temp_dir(&format!("sig{}", signal.to_ascii_lowercase()));
    let ds = dir.join("rec.zarr");
    let rig = fake_rig();
    let (rig, ds_arg) = (rig.to_str().expect("utf-8"), ds.to_str().expect("utf-8"));
    // A second of the episode (about ten ticks), then the signal.
    let Signalled {
        code: got,
        stdout,
        stderr,
    } = signal_after(
        &[
            "record",
            "--config",
            rig,
            "--task",
            "coin",
            "--episodes",
            "1",
            "--episode-s",
            "60",
            "--json",
            "--out",
            ds_arg,
        ],
        "episode started",
        Duration::from_millis(1200),
        signal,
    );
    assert_eq!(got, Some(code), "128 + {name}:\n{stdout}\n{stderr}");
    assert!(
        stderr.contains(&format!(
            "recording stopped: {name} received (the open episode was saved)"
        )),
        "{stderr}"
    );
    assert_follower_left_safe(&stdout);
    let summary: serde_json::Value =
        serde_json::from_str(stdout.lines().last().unwrap_or_default())
            .unwrap_or_else(|e| panic!("JSON summary ({e}):\n{stdout}"));
    assert_eq!(summary["ended_by"], format!("{name} received"), "{summary}");
    let report = fingereye_data::validate(&ds);
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(report.episodes, 1, "the open episode was committed");
    assert!(report.frames >= 5, "{} frames kept", report.frames);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigterm_during_a_grasp_on_the_fake_rig_stops_the_arm_and_holds_the_hand() {
    let _turn = take_turn();
    let rig = fake_rig();
    // Half a second into the hand's move to the initial pose: the hand is moving, the arm is ready.
    let Signalled {
        code,
        stdout,
        stderr,
    } = signal_after(
        &["grasp", "--config", rig.to_str().expect("utf-8")],
        "moving the hand to the grasp's initial pose",
        Duration::from_millis(500),
        "TERM",
    );
    assert_eq!(code, Some(143), "128 + SIGTERM:\n{stdout}\n{stderr}");
    assert!(
        stderr.contains("grasp stopped: SIGTERM received"),
        "{stderr}"
    );
    assert_follower_left_safe(&stdout);
    assert!(
        !stdout.contains("Lifted"),
        "the grasp ran to its end:\n{stdout}"
    );
}

#[test]
fn a_grasp_on_the_fake_rig_that_ends_normally_leaves_the_arm_stopped_too() {
    let _turn = take_turn();
    let o = Command::new(env!("CARGO_BIN_EXE_fingereye"))
        .args(["grasp", "--config"])
        .arg(fake_rig())
        .output()
        .expect("the fingereye binary runs");
    let stdout = String::from_utf8_lossy(&o.stdout);
    // The fakes replay frames on their own clock, so the outcome varies (lifted: 0, not: 1); either way
    // the run ended in the controller and the follower was left safe.
    assert!(
        matches!(o.status.code(), Some(0 | 1)),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("grape: "), "{stdout}");
    assert_follower_left_safe(&stdout);
}

#[test]
fn sigterm_ends_a_serving_teleop_leader_with_its_counters() {
    let _turn = take_turn();
    let endpoint = free_endpoint();
    let rig = fake_rig();
    let Signalled {
        code,
        stdout,
        stderr,
    } = signal_after(
        &[
            "teleop",
            "leader",
            "--config",
            rig.to_str().expect("utf-8"),
            "--bind",
            &endpoint,
        ],
        "leader serving on",
        Duration::from_millis(300),
        "TERM",
    );
    assert_eq!(code, Some(143), "128 + SIGTERM:\n{stdout}\n{stderr}");
    assert!(stdout.contains("answered 0 request(s)"), "{stdout}");
    assert!(
        stderr.contains("leader stopped: SIGTERM received"),
        "{stderr}"
    );
}

#[test]
fn sigint_during_the_tare_ends_a_recording_with_130_and_no_episode() {
    let _turn = take_turn();
    let dir = temp_dir("sigtare");
    let ds = dir.join("rec.zarr");
    let rig = fake_rig();
    let Signalled {
        code,
        stdout,
        stderr,
    } = signal_after(
        &[
            "record",
            "--config",
            rig.to_str().expect("utf-8"),
            "--task",
            "coin",
            "--episodes",
            "1",
            "--out",
            ds.to_str().expect("utf-8"),
        ],
        "waiting for the tare",
        Duration::ZERO,
        "INT",
    );
    assert_eq!(code, Some(130), "128 + SIGINT:\n{stdout}\n{stderr}");
    assert!(
        stderr.contains("stopped: SIGINT received (the rig was left safe)"),
        "{stderr}"
    );
    assert!(!ds.join("meta").exists(), "no dataset was started");
    let _ = std::fs::remove_dir_all(&dir);
}
