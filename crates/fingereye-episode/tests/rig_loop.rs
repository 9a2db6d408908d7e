//! End to end on fakes only: a leader hand (and arm) served over ZeroMQ, follower hand and arm, three
//! fake cameras (two FingerEye modules and a wrist camera) through the live sensing service, a 10 Hz
//! recording of two episodes that passes dataset validation; and the documented fault behaviour of a
//! camera unplug, a servo that stops answering and an xArm error code.

use std::sync::mpsc::{channel, Sender};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use fingereye_data::{Dataset, Values};
use fingereye_episode::rig::{
    rig_dataset_spec as dataset_spec, run_realtime, LeaderSource, LoopCommand, LoopSummary,
    RigDevices, RigEnv,
};
use fingereye_episode::source::EpisodeStart;
use fingereye_episode::{ActionSource, Env, Needs};
use fingereye_hw::fake_rig::{FakeRig, FakeRigOptions};
use fingereye_hw::record::LoopConfig;

mod common;
use common::{temp_dir, wait_for_tare};

/// Each test runs a whole rig in real time (cameras, two sensing threads, leader, 10 Hz loop); run
/// side by side on a 2-core machine they starve each other's deadlines, so they take turns.
static ONE_RIG_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Sends the commands of a script: (delay before, command).
fn script(
    tx: Sender<LoopCommand>,
    steps: Vec<(Duration, LoopCommand)>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        for (delay, cmd) in steps {
            std::thread::sleep(delay);
            if tx.send(cmd).is_err() {
                return;
            }
        }
    })
}

fn f32s(v: Values) -> Vec<f32> {
    match v {
        Values::F32(v) => v,
        other => panic!("f32 expected, got {other:?}"),
    }
}

fn i64s(v: Values) -> Vec<i64> {
    match v {
        Values::I64(v) => v,
        other => panic!("i64 expected, got {other:?}"),
    }
}

fn leader_pose(t: f64) -> [f64; 16] {
    let mut q = [0.0; 16];
    q[1] = 0.4 + 0.2 * (t * 3.0).sin();
    q[2] = 0.1;
    q[12] = 0.9;
    q[13] = 0.2 * (t * 2.0).cos();
    q
}

fn print_summary(what: &str, s: &LoopSummary) {
    println!(
        "{what}: ticks {} recorded {} rejected (stale {}, skew {}, no action {}) overruns {} | \
         jitter median {:.2} ms p99 {:.2} ms max {:.2} ms | skew median {:.1} ms p99 {:.1} ms | ended_by {:?}",
        s.ticks,
        s.recorded,
        s.rejected_stale_camera,
        s.rejected_skew,
        s.rejected_no_action,
        s.overruns,
        s.jitter.median_s * 1e3,
        s.jitter.p99_s * 1e3,
        s.jitter.max_s * 1e3,
        s.skew.median_s * 1e3,
        s.skew.p99_s * 1e3,
        s.ended_by
    );
}

#[test]
fn two_teleoperated_episodes_at_10_hz_pass_validation() {
    let _turn = ONE_RIG_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let rig = FakeRig::start(&FakeRigOptions {
        with_arm: true,
        ..FakeRigOptions::default()
    })
    .expect("fake rig");
    wait_for_tare(&rig);
    let feeds = rig.feeds();
    let modules = rig.sensing().expect("sensing").module_names().to_vec();
    let cfg = LoopConfig::default();
    let spec = dataset_spec("coin_standing", &cfg, &feeds, &modules, &rig_joints()).expect("spec");
    let dir = temp_dir("e2e");
    let mut ds = Dataset::create(&dir, &spec).expect("dataset");

    let mut hand = rig.follower_hand().expect("follower hand");
    let mut arm = rig
        .follower_arm()
        .expect("arm")
        .expect("the rig has an arm");
    let actions = rig.teleop_actions().expect("teleop");
    let (tx, rx) = channel();
    let s = Duration::from_millis(1500);
    let cmds = script(
        tx,
        vec![
            (Duration::from_millis(300), LoopCommand::Start),
            (s, LoopCommand::Save),
            (Duration::from_millis(300), LoopCommand::Start),
            (Duration::from_millis(500), LoopCommand::Discard),
            (Duration::from_millis(200), LoopCommand::Start),
            (s, LoopCommand::Save),
            (Duration::from_millis(200), LoopCommand::Stop),
        ],
    );
    // The operator moves the leader hand while the loop runs.
    let leader_bus = rig.leader_bus.clone();
    let mover = std::thread::spawn(move || {
        let cfg = fingereye_hw::dxl::leap::LeapConfig::default();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(6) {
            let q = leader_pose(t0.elapsed().as_secs_f64());
            let mut st = leader_bus.state();
            for (id, &qi) in q.iter().enumerate() {
                st.set_present_ticks(id as u8, cfg.to_ticks(qi));
            }
            drop(st);
            std::thread::sleep(Duration::from_millis(10));
        }
    });
    let summary = {
        let mut env = RigEnv::new(
            "coin_standing",
            cfg.clone(),
            RigDevices {
                feeds,
                sensing: rig.sensing(),
                hand: &mut hand,
                arm: Some(&mut arm),
            },
        )
        .expect("rig");
        run_realtime(
            &mut env,
            &mut LeaderSource(actions),
            Some(&mut ds),
            &rx,
            Some(200),
        )
        .expect("loop runs")
    };
    cmds.join().expect("script");
    mover.join().expect("mover");
    print_summary("recording", &summary);
    assert_eq!(summary.ended_by, None);
    assert_eq!(summary.episodes.len(), 2, "two saved episodes");
    assert_eq!(summary.discarded, 1);
    // 1.5 s at 10 Hz is 15 ticks per episode; a loaded machine may reject a few, a loop that lost
    // its schedule or its frames would keep far fewer (or more).
    for ep in &summary.episodes {
        let n = ep.end - ep.start;
        assert!((8..=17).contains(&n), "episode {} has {n} frames", ep.index);
    }
    // Deadline scheduling: the typical tick lands on time (a loop that slept a period after its work,
    // instead of to the next deadline, would be late by its work time on every tick; the tail is
    // left to the machine: a shared VM stalls for hundreds of ms now and then), and every stream is
    // fresher than the skew limit at most ticks (a loop that read stale buffers would not be).
    assert_eq!(summary.jitter.n, summary.ticks as usize);
    assert!(
        summary.jitter.median_s < 0.010,
        "jitter {:?}",
        summary.jitter
    );
    assert!(
        summary.skew.median_s < cfg.max_skew_s,
        "skew {:?} against {} s",
        summary.skew,
        cfg.max_skew_s
    );
    assert!(
        summary.rejected_skew * 5 <= summary.recorded,
        "{} steps rejected for skew against {} recorded",
        summary.rejected_skew,
        summary.recorded
    );
    drop(ds);

    let report = fingereye_data::validate(&dir);
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(report.episodes, 2);
    let ds = Dataset::open_read_only(&dir).expect("reopen");
    // What was recorded is what the streams said: tip images are the rendered plate (grey), the
    // follower's joints follow the leader's commands one tick later, ΔL is valid and stamped.
    let valid = ds
        .read_episode("obs/index/delta_l_valid", 0)
        .expect("valid");
    let valid = match valid.values {
        Values::U8(v) => v,
        other => panic!("u8 expected, got {other:?}"),
    };
    assert!(
        valid.iter().filter(|&&v| v == 1).count() * 10 >= valid.len() * 8,
        "{valid:?}"
    );
    let action = ds.read_episode("action", 0).expect("action");
    let action = f32s(action.values);
    let q = ds.read_episode("obs/joint_pos", 0).expect("q");
    let q = f32s(q.values);
    let n = q.len() / 23;
    let tick = 2.0 * std::f32::consts::PI / 4096.0;
    let mut followed = 0;
    for k in 1..n {
        // Leap joint 1 (index MCP) is element 7 + 1.
        if (q[k * 23 + 8] - action[(k - 1) * 23 + 8]).abs() <= 1.5 * tick {
            followed += 1;
        }
    }
    assert!(
        followed * 10 >= (n - 1) * 7,
        "the follower tracked the leader on {followed} of {} steps",
        n - 1
    );
    let caps = ds
        .read_episode("obs/index_tip/capture_ns", 0)
        .expect("capture");
    let caps = i64s(caps.values);
    let ts = ds.read_episode("timestamp_ns", 0).expect("ts");
    let ts = i64s(ts.values);
    for (c, t) in caps.iter().zip(&ts) {
        assert!(
            *c > 0 && c <= t && t - c < 100_000_000,
            "capture {c} vs tick {t}"
        );
    }
    let (leader, sensing) = rig.shutdown();
    println!("leader {leader:?}");
    for m in &sensing {
        println!(
            "sensing {}: {} frames, {} valid, latency median {:.1} ms p99 {:.1} ms",
            m.name,
            m.frames,
            m.valid,
            m.latency_median_s * 1e3,
            m.latency_p99_s * 1e3
        );
        assert!(m.frames > 50, "{m:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// What happens at a tick of an episode in [`episode_with_fault`].
enum At<'a> {
    /// A command to the loop (read at the next tick).
    Send(LoopCommand),
    /// A fault injected into the rig.
    Fault(Box<dyn FnOnce() + Send + 'a>),
}

/// The leader's actions, with events at given ticks of the episode (counted in the loop's own `act`
/// calls since the episode began, so that a loaded machine changes when they happen in wall time, never
/// how many frames come before them).
struct Scripted<'a> {
    inner: LeaderSource,
    acts: u64,
    events: Vec<(u64, At<'a>)>,
    commands: Sender<LoopCommand>,
}

impl ActionSource for Scripted<'_> {
    fn name(&self) -> String {
        self.inner.name()
    }
    fn begin(
        &mut self,
        envs: &dyn Env,
        env: usize,
        start: EpisodeStart,
    ) -> fingereye_episode::Result<()> {
        self.acts = 0;
        self.inner.begin(envs, env, start)
    }
    fn needs(&self, env: usize) -> Needs {
        self.inner.needs(env)
    }
    fn act(
        &mut self,
        envs: &dyn Env,
        ids: &[usize],
        actions: &mut [Vec<f32>],
    ) -> fingereye_episode::Result<()> {
        self.acts += 1;
        while self.events.first().is_some_and(|(at, _)| *at <= self.acts) {
            match self.events.remove(0).1 {
                At::Send(cmd) => self.commands.send(cmd).expect("the loop listens"),
                At::Fault(fault) => fault(),
            }
        }
        self.inner.act(envs, ids, actions)
    }
}

/// Runs one episode on the fake rig: Start at once, then `events` at their ticks of the episode;
/// returns the loop's summary.
fn episode_with_fault(rig: &FakeRig, ds: &mut Dataset, events: Vec<(u64, At<'_>)>) -> LoopSummary {
    let mut hand = rig.follower_hand().expect("hand");
    let mut arm = rig.follower_arm().expect("arm").expect("arm");
    let (tx, rx) = channel();
    tx.send(LoopCommand::Start).expect("queued");
    let mut source = Scripted {
        inner: LeaderSource(rig.teleop_actions().expect("teleop")),
        acts: 0,
        events,
        commands: tx,
    };
    let mut env = RigEnv::new(
        "coin_standing",
        LoopConfig::default(),
        RigDevices {
            feeds: rig.feeds(),
            sensing: rig.sensing(),
            hand: &mut hand,
            arm: Some(&mut arm),
        },
    )
    .expect("rig");
    run_realtime(&mut env, &mut source, Some(ds), &rx, Some(100)).expect("runs")
}

#[test]
fn faults_end_in_their_documented_behaviour_and_lose_nothing() {
    let _turn = ONE_RIG_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let rig = FakeRig::start(&FakeRigOptions {
        with_arm: true,
        ..FakeRigOptions::default()
    })
    .expect("fake rig");
    wait_for_tare(&rig);
    let modules = rig.sensing().expect("sensing").module_names().to_vec();
    let dir = temp_dir("faults");
    let spec = dataset_spec(
        "coin_standing",
        &LoopConfig::default(),
        &rig.feeds(),
        &modules,
        &rig_joints(),
    )
    .expect("spec");
    let mut ds = Dataset::create(&dir, &spec).expect("dataset");

    // 1. A camera unplugs mid-episode: its steps are rejected (not filled in), it rejoins, the
    //    episode goes on and is saved.
    let cam = rig.cameras[0].clone();
    let summary = episode_with_fault(
        &rig,
        &mut ds,
        vec![
            (
                6,
                At::Fault(Box::new(move || cam.unplug_now(Duration::from_millis(600)))),
            ),
            (30, At::Send(LoopCommand::Save)),
            (30, At::Send(LoopCommand::Stop)),
        ],
    );
    print_summary("camera unplug", &summary);
    assert_eq!(summary.ended_by, None);
    assert_eq!(summary.episodes.len(), 1);
    assert!(summary.rejected_stale_camera >= 3, "{summary:?}");
    let ep = &summary.episodes[0];
    assert!(
        ep.end - ep.start >= 10,
        "frames after the rejoin were recorded: {ep:?}"
    );
    assert!(
        ep.drop_events >= 1,
        "the gap shows in the episode's timing: {ep:?}"
    );
    let rejected = ep
        .attrs
        .get("rejected_steps")
        .and_then(|v| v.as_array())
        .map_or(0, Vec::len);
    assert!(rejected >= 3);
    let status = rig.streams[0].status();
    assert!(
        status.reconnects >= 1 && !status.gaps.is_empty(),
        "{status:?}"
    );

    // 2. A servo stops answering: the hand holds (its configured policy), the loop stops with a
    //    message naming the servo, and the frames recorded so far are committed.
    let bus = rig.follower_bus.clone();
    let summary = episode_with_fault(
        &rig,
        &mut ds,
        vec![(
            10,
            At::Fault(Box::new(move || {
                bus.state().silent.insert(3);
            })),
        )],
    );
    print_summary("silent servo", &summary);
    let why = summary.ended_by.clone().expect("the loop stopped");
    assert!(
        why.contains("follower hand") && why.contains("servo 3"),
        "{why}"
    );
    assert!(why.contains("Held"), "the hand holds, as configured: {why}");
    assert_eq!(summary.episodes.len(), 1);
    let ep = &summary.episodes[0];
    assert!(ep.end - ep.start >= 5, "{ep:?}");
    assert!(ep.attrs.contains_key("ended_by"));
    rig.follower_bus.state().silent.clear();

    // 3. The xArm reports an error code: the client refuses to go on, the loop stops the arm and
    //    ends, the episode is committed.
    let fake = rig.arm_fake.as_ref().expect("fake arm");
    let stops_before = fake.state().stops;
    let summary = episode_with_fault(
        &rig,
        &mut ds,
        vec![(10, At::Fault(Box::new(|| fake.inject_codes(22, 0))))],
    );
    print_summary("xArm error", &summary);
    let why = summary.ended_by.clone().expect("the loop stopped");
    assert!(why.contains("follower arm") && why.contains("22"), "{why}");
    assert!(fake.state().stops > stops_before, "the arm was sent a stop");
    assert_eq!(summary.episodes.len(), 1);
    assert!(summary.episodes[0].end - summary.episodes[0].start >= 5);

    drop(ds);
    let report = fingereye_data::validate(&dir);
    assert!(report.problems.is_empty(), "{:?}", report.problems);
    assert_eq!(report.episodes, 3);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The fake rig's joints: its xArm7, then its LEAP Hand.
fn rig_joints() -> fingereye_control::JointLayout {
    fingereye_control::JointLayout::new([
        fingereye_control::JointGroup::xarm7(),
        fingereye_control::JointGroup::leap_hand(),
    ])
}
