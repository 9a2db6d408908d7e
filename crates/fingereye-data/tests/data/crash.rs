//! SIGKILL during recording loses at most the frame being written: the test re-executes its own binary as
//! a child recorder and kills it (`Child::kill` sends SIGKILL on Unix) at different moments; the committed
//! episodes stay bit-identical and the open one is recovered from its write-ahead log.
#![allow(clippy::unwrap_used, clippy::single_range_in_vec_init)]

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;
use fingereye_data::crash_points::{self, CommitStage};
use fingereye_data::{validate, Dataset, OpenEpisode};

const CHILD_DIR: &str = "FE_DATA_CRASH_DIR";
const CHILD_MODE: &str = "FE_DATA_CRASH_MODE";
const CHILD_STAGE: &str = "FE_DATA_CRASH_STAGE";

/// Frames of the episode whose commit the `commit-at` child is killed inside.
const KILLED_COMMIT_LEN: u64 = 7;

/// Episode `ep`'s length in the child (short after the third, so that kills often land inside commits).
fn len_of(ep: u64) -> u64 {
    if ep < 3 {
        5 + 3 * ep
    } else {
        1 + ep % 3
    }
}

/// Child mode only (does nothing in a normal run): records until killed.
/// Mode `open`: 3 committed episodes, then one open episode appended to forever, each appended frame's
/// count published (atomically) in `<dir>.progress` once `append` returned.
/// Mode `commits`: commits episodes back to back forever.
/// Mode `commit-at`: 3 committed episodes, then SIGKILL to itself at the stage `FE_DATA_CRASH_STAGE`
/// names inside the fourth episode's commit.
#[test]
fn crash_child() {
    let (Ok(dir), Ok(mode)) = (std::env::var(CHILD_DIR), std::env::var(CHILD_MODE)) else {
        return;
    };
    let dir = PathBuf::from(dir);
    let s = spec();
    let mut ds = Dataset::create(&dir, &s).unwrap();
    if mode == "commit-at" {
        let stage = std::env::var(CHILD_STAGE).unwrap();
        KILL_AT.set(parse_stage(&stage)).unwrap();
        assert!(crash_points::install(kill_self_at_armed_stage));
        for ep in 0..3 {
            record(&mut ds, ep, len_of(ep));
        }
        ARMED.store(true, std::sync::atomic::Ordering::SeqCst);
        record(&mut ds, 3, KILLED_COMMIT_LEN);
        panic!("the commit passed stage {stage} without being killed");
    }
    let ready = dir.with_extension("ready");
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut ep = 0;
    while Instant::now() < deadline {
        if mode == "open" && ep == 3 {
            let mut w = ds.begin_episode().unwrap();
            let mut i = 0;
            let progress = dir.with_extension("progress");
            let tmp = dir.with_extension("progress.tmp");
            while Instant::now() < deadline {
                w.append(&frame(&s, ep, i)).unwrap();
                i += 1;
                std::fs::write(&tmp, i.to_string()).unwrap();
                std::fs::rename(&tmp, &progress).unwrap();
                if i == 4 {
                    std::fs::write(&ready, b"").unwrap();
                }
            }
            return;
        }
        record(&mut ds, ep, len_of(ep));
        ep += 1;
        if mode == "commits" && ep == 3 {
            std::fs::write(&ready, b"").unwrap();
        }
    }
}

static KILL_AT: std::sync::OnceLock<CommitStage> = std::sync::OnceLock::new();
static ARMED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// `chunks`, `shape:<i>`, `synced`, `commit-point`, `ends`, `log-removed`.
fn parse_stage(s: &str) -> CommitStage {
    match s.split_once(':') {
        Some(("shape", i)) => CommitStage::ShapeStored(i.parse().unwrap()),
        _ => match s {
            "chunks" => CommitStage::ChunksFlushed,
            "synced" => CommitStage::ShapesSynced,
            "commit-point" => CommitStage::CommitPointWritten,
            "ends" => CommitStage::EndsWritten,
            "log-removed" => CommitStage::LogRemoved,
            other => panic!("unknown stage {other}"),
        },
    }
}

/// The child's commit hook: a real SIGKILL (no destructor, no flush runs) at the chosen stage of the
/// armed commit.
fn kill_self_at_armed_stage(stage: CommitStage) {
    if ARMED.load(std::sync::atomic::Ordering::SeqCst) && KILL_AT.get() == Some(&stage) {
        let _ = Command::new("kill")
            .args(["-KILL", &std::process::id().to_string()])
            .status();
        loop {
            std::thread::sleep(Duration::from_secs(1));
        }
    }
}

/// Starts the child recorder in `mode` on `dir` and waits until it says it is ready.
fn spawn_ready_child(dir: &Path, mode: &str) -> std::process::Child {
    let ready = dir.with_extension("ready");
    let _ = std::fs::remove_file(&ready);
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "crash::crash_child",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_DIR, dir)
        .env(CHILD_MODE, mode)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !ready.exists() {
        assert!(child.try_wait().unwrap().is_none(), "child exited early");
        assert!(
            t0.elapsed() < Duration::from_secs(30),
            "child never got ready"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    child
}

fn run_and_kill(dir: &Path, mode: &str, delay: Duration) {
    let mut child = spawn_ready_child(dir, mode);
    std::thread::sleep(delay);
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(!status.success(), "the child must die by the signal");
    let _ = std::fs::remove_file(dir.with_extension("ready"));
}

/// Whether committed episode `i` is one recovered from a log.
fn recovered(ds: &Dataset, i: usize) -> bool {
    ds.episode_meta(i)
        .and_then(|m| m.attrs.get("ended_by"))
        .is_some_and(|v| v == "recovered")
}

fn check_after_crash(dir: &Path, expect_episodes: Option<usize>) -> (usize, bool) {
    // Before any reopen the dataset validates: committed episodes are readable, and a kill inside a
    // commit's metadata renames is reported as an interrupted commit (a note), not as corruption.
    let report = validate(dir);
    assert!(report.is_ok(), "before reopen: {report}");
    let in_commit = report
        .notes
        .iter()
        .any(|n| n.contains("commit was interrupted"));
    let ds = Dataset::open(dir).unwrap();
    let n = ds.num_episodes();
    if let Some(e) = expect_episodes {
        assert_eq!(n, e, "{:?}", ds.recovery());
    }
    for i in 0..n {
        let len = ds.episodes()[i].end - ds.episodes()[i].start;
        if recovered(&ds, i) {
            // Only the last episode can be a recovered one: a prefix of what the recorder appended.
            assert_eq!(i, n - 1);
            assert!(len >= 1 && len <= len_of(i as u64), "{len}");
        } else {
            assert_eq!(len, len_of(i as u64));
        }
        assert_episode(&ds, i, i as u64);
    }
    drop(ds);
    let report = validate(dir);
    assert!(
        report.is_ok() && report.notes.is_empty(),
        "after reopen: {report}"
    );
    // Recording goes on after recovery.
    let mut ds = Dataset::open(dir).unwrap();
    assert!(ds.recovery().is_clean());
    record(&mut ds, 100, 6);
    assert_episode(&ds, n, 100);
    assert!(validate(dir).is_ok());
    (n, in_commit)
}

/// Kill delays (ms) of the open-episode runs: spread over the first 60 ms of the open episode by a fixed
/// hash, the same in every run of the test.
fn kill_delays(n: usize) -> Vec<u64> {
    let mut x = 0x2545_F491_4F6C_DD1Du64;
    (0..n)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x % 60
        })
        .collect()
}

#[test]
fn sigkill_at_20_moments_of_an_open_episode_loses_at_most_the_frame_being_written() {
    let committed = len_of(0) + len_of(1) + len_of(2);
    for (run, delay_ms) in kill_delays(20).into_iter().enumerate() {
        let dir = scratch(&format!("kill-open-{run}"));
        run_and_kill(&dir, "open", Duration::from_millis(delay_ms));
        let appended: u64 = std::fs::read_to_string(dir.with_extension("progress"))
            .unwrap()
            .parse()
            .unwrap();
        let ds = Dataset::open_read_only(&dir).unwrap();
        assert_eq!(ds.num_episodes(), 3);
        for i in 0..3 {
            assert_episode(&ds, i, i as u64);
        }
        drop(ds);
        let report = validate(&dir);
        assert!(report.is_ok(), "{report}");
        assert!(
            report.notes.iter().any(|n| n.contains("complete frames")),
            "{report}"
        );
        let ds = Dataset::open(&dir).unwrap();
        let rec = ds
            .recovery()
            .recovered_episode
            .clone()
            .expect("the open episode is recovered");
        assert_eq!((rec.index, rec.start_frame), (3, committed));
        // Every frame whose append returned is back; at most one more (the one being written) may be.
        assert!(
            rec.frames >= appended && rec.frames <= appended + 1,
            "run {run}: {} frames recovered, {appended} appended",
            rec.frames
        );
        assert!(recovered(&ds, 3));
        for i in 0..4 {
            assert_episode(&ds, i, i as u64);
        }
        println!(
            "run {run} (kill after {delay_ms} ms): {}",
            fingereye_data::describe_recovery(ds.recovery())
        );
        drop(ds);
        assert!(validate(&dir).is_ok() && validate(&dir).notes.is_empty());
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_file(dir.with_extension("progress"));
    }
}

#[test]
fn an_open_episode_can_be_discarded_instead() {
    let dir = scratch("kill-open-discard");
    run_and_kill(&dir, "open", Duration::from_millis(5));
    let ds = Dataset::open_with(&dir, OpenEpisode::Discard).unwrap();
    let dropped = ds
        .recovery()
        .dropped_episode
        .clone()
        .expect("the open episode is reported");
    assert!(ds.recovery().recovered_episode.is_none());
    assert_eq!(dropped.start_frame, len_of(0) + len_of(1) + len_of(2));
    assert!(dropped.frames_at_least >= 4, "{dropped:?}");
    drop(ds);
    check_after_crash(&dir, Some(3));
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(dir.with_extension("progress"));
}

#[test]
fn sigkill_between_and_inside_commits_keeps_every_committed_episode() {
    let mut seen = Vec::new();
    for (run, delay_ms) in [2u64, 20, 45, 80, 130, 190].into_iter().enumerate() {
        let dir = scratch(&format!("kill-commits-{run}"));
        run_and_kill(&dir, "commits", Duration::from_millis(delay_ms));
        let (n, in_commit) = check_after_crash(&dir, None);
        assert!(n >= 3);
        seen.push((n, in_commit));
        let _ = std::fs::remove_dir_all(&dir);
    }
    println!("(episodes committed before the kill, killed inside a commit): {seen:?}");
}

#[test]
fn a_second_writer_is_refused_while_the_first_lives_and_admitted_once_it_is_killed() {
    let dir = std::env::temp_dir().join(format!("fe-data-lock-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut child = spawn_ready_child(&dir, "open");
    // While the child records its open episode: a writer is refused, a reader is not (and sees the
    // three committed episodes).
    let err = Dataset::open(&dir).expect_err("the live recorder holds the lock");
    assert!(matches!(err, fingereye_data::DataError::Locked(_)), "{err}");
    assert!(
        err.to_string().contains("open for writing elsewhere"),
        "{err}"
    );
    let reader = Dataset::open_read_only(&dir).expect("readers are not locked out");
    assert_eq!(reader.episodes().len(), 3);
    drop(reader);
    child.kill().unwrap();
    let _ = child.wait().unwrap();
    // A dead process holds nothing: the next writer opens (and recovers the open episode).
    let ds = Dataset::open(&dir).expect("the lock died with the recorder");
    assert!(ds.recovery().recovered_episode.is_some());
    // In one process, too, a second writable handle is refused until the first is dropped.
    assert!(matches!(
        Dataset::open(&dir),
        Err(fingereye_data::DataError::Locked(_))
    ));
    drop(ds);
    Dataset::open(&dir).expect("released on drop");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_file(dir.with_extension("ready"));
}

/// What a kill at each stage of a commit leaves, made deterministic by the commit's crash points: the
/// committed episodes are untouched; before the commit point the episode comes back from its log (every
/// appended frame, marked recovered); from the commit point on it is a committed episode. `validate`
/// before the reopen reports the interrupted commit as a note, never as corruption.
#[test]
fn sigkill_at_every_stage_of_a_commit_keeps_or_recovers_the_episode() {
    let arrays = spec().arrays.len() + 1; // the spec's arrays and timestamp_ns
    let mut stages: Vec<(String, bool, Option<&str>)> = vec![("chunks".into(), true, None)];
    for i in [0, arrays / 2, arrays - 2] {
        stages.push((
            format!("shape:{i}"),
            true,
            Some("interrupted while the arrays' lengths were being stored"),
        ));
    }
    stages.push((format!("shape:{}", arrays - 1), true, None));
    stages.push(("synced".into(), true, None));
    stages.push((
        "commit-point".into(),
        false,
        Some("interrupted after its commit point"),
    ));
    stages.push(("ends".into(), false, None));
    stages.push(("log-removed".into(), false, None));
    for (stage, recovers, note) in stages {
        let dir = scratch(&format!("kill-commit-{}", stage.replace(':', "-")));
        let status = Command::new(std::env::current_exe().unwrap())
            .args([
                "crash::crash_child",
                "--exact",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(CHILD_DIR, &dir)
            .env(CHILD_MODE, "commit-at")
            .env(CHILD_STAGE, &stage)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .unwrap();
        use std::os::unix::process::ExitStatusExt;
        assert_eq!(
            status.signal(),
            Some(9),
            "{stage}: the child must die by SIGKILL"
        );
        let report = validate(&dir);
        assert!(report.is_ok(), "{stage}, before reopen: {report}");
        if let Some(note) = note {
            assert!(
                report.notes.iter().any(|n| n.contains(note)),
                "{stage}: expected a note with {note:?}: {report}"
            );
        }
        let ds = Dataset::open(&dir).unwrap();
        assert_eq!(ds.num_episodes(), 4, "{stage}: {:?}", ds.recovery());
        for i in 0..3 {
            assert_eq!(
                ds.episodes()[i].end - ds.episodes()[i].start,
                len_of(i as u64)
            );
            assert!(!recovered(&ds, i));
            assert_episode(&ds, i, i as u64);
        }
        let last = &ds.episodes()[3];
        assert_eq!(last.end - last.start, KILLED_COMMIT_LEN, "{stage}");
        assert_eq!(recovered(&ds, 3), recovers, "{stage}: {:?}", ds.recovery());
        assert_eq!(
            ds.recovery().recovered_episode.is_some(),
            recovers,
            "{stage}"
        );
        assert_episode(&ds, 3, 3);
        drop(ds);
        let report = validate(&dir);
        assert!(
            report.is_ok() && report.notes.is_empty(),
            "{stage}, after reopen: {report}"
        );
        let mut ds = Dataset::open(&dir).unwrap();
        assert!(ds.recovery().is_clean(), "{stage}");
        record(&mut ds, 100, 6);
        assert_episode(&ds, 4, 100);
        drop(ds);
        assert!(validate(&dir).is_ok(), "{stage}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
