//! The rig is left safe on every exit path of the episode loop: a normal end, a panicking action
//! source, a fault, and an error return or unwind that only drops the environment. Each test checks what
//! the fake follower arm and hand received last.

use std::sync::mpsc::channel;
use std::sync::Mutex;

use fingereye_data::Dataset;
use fingereye_episode::rig::{
    rig_dataset_spec, run_realtime, LeaderSource, LoopCommand, RigDevices, RigEnv,
};
use fingereye_episode::source::EpisodeStart;
use fingereye_episode::{ActionSource, Env, Needs};
use fingereye_hw::dxl::fake::FakeBus;
use fingereye_hw::dxl::leap::{FailurePolicy, LeapConfig, LeapHand};
use fingereye_hw::fake_rig::{FakeRig, FakeRigOptions, FollowerState};
use fingereye_hw::record::{LoopConfig, OpenEpisode};

mod common;
use common::{temp_dir, wait_for_tare};

/// Whole rigs in real time starve each other's deadlines on two cores: one at a time.
static ONE_RIG_AT_A_TIME: Mutex<()> = Mutex::new(());

fn rig() -> FakeRig {
    let rig = FakeRig::start(&FakeRigOptions {
        with_arm: true,
        ..FakeRigOptions::default()
    })
    .expect("fake rig");
    wait_for_tare(&rig);
    rig
}

/// Moves the follower's servos off their goals, as a hand caught mid-motion is: a hold must then
/// re-aim every goal at where the joint is.
fn catch_mid_motion(bus: &FakeBus) {
    let mut st = bus.state();
    for id in 0..16u8 {
        st.set_present_ticks(id, 2048 + 300 + i32::from(id));
    }
}

fn assert_arm_stopped(s: &FollowerState, stops_before: usize) {
    assert!(
        s.arm_stops.is_some_and(|n| n > stops_before),
        "the arm received no stop: {s}"
    );
    assert_eq!(
        s.arm_last_request,
        Some(fingereye_hw::xarm::protocol::reg::SET_STATE),
        "the arm's last request was not the stop: {s}"
    );
}

fn assert_hand_held(s: &FollowerState) {
    assert_eq!(s.hand_torque_on, s.hand_servos, "{s}");
    assert_eq!(
        s.hand_goal_error_ticks, 0,
        "the hand was not told to hold: {s}"
    );
}

/// Delegates to the leader for `ok_ticks` actions, then catches the follower mid-motion and panics.
struct PanicsAfter {
    inner: LeaderSource,
    ok_ticks: usize,
    follower: FakeBus,
}

impl ActionSource for PanicsAfter {
    fn name(&self) -> String {
        "panics".into()
    }
    fn begin(
        &mut self,
        envs: &dyn Env,
        env: usize,
        start: EpisodeStart,
    ) -> fingereye_episode::Result<()> {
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
        if self.ok_ticks == 0 {
            catch_mid_motion(&self.follower);
            panic!("injected policy failure");
        }
        self.ok_ticks -= 1;
        self.inner.act(envs, ids, actions)
    }
}

fn run_with(
    rig: &FakeRig,
    hand: &mut dyn fingereye_control::Hand,
    cfg: LoopConfig,
    source: &mut dyn ActionSource,
    ds: &mut Dataset,
    before_end: impl FnOnce(&FakeRig),
) -> fingereye_episode::rig::LoopSummary {
    let mut arm = rig.follower_arm().expect("arm").expect("arm");
    let (tx, rx) = channel();
    tx.send(LoopCommand::Start).expect("start");
    drop(tx);
    let mut env = RigEnv::new(
        "coin_standing",
        cfg,
        RigDevices {
            feeds: rig.feeds(),
            sensing: rig.sensing(),
            hand,
            arm: Some(&mut arm),
        },
    )
    .expect("rig");
    let summary = run_realtime(&mut env, source, Some(ds), &rx, Some(30)).expect("runs");
    before_end(rig);
    drop(env);
    summary
}

#[test]
fn a_panicking_policy_ends_the_loop_with_the_episode_kept_and_the_rig_safe() {
    let _turn = ONE_RIG_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let rig = rig();
    let modules = rig.sensing().expect("sensing").module_names().to_vec();
    for (on_fault, kept) in [(OpenEpisode::Commit, 1), (OpenEpisode::Discard, 0)] {
        let cfg = LoopConfig {
            on_fault,
            ..LoopConfig::default()
        };
        let dir = temp_dir("panic");
        let spec = rig_dataset_spec("coin_standing", &cfg, &rig.feeds(), &modules, &rig_joints())
            .expect("spec");
        let mut ds = Dataset::create(&dir, &spec).expect("dataset");
        let stops_before = rig.follower_state().arm_stops.unwrap_or(0);
        let mut hand = rig.follower_hand().expect("hand");
        let mut source = PanicsAfter {
            inner: LeaderSource(rig.teleop_actions().expect("teleop")),
            ok_ticks: 8,
            follower: rig.follower_bus.clone(),
        };
        let summary = run_with(&rig, &mut hand, cfg, &mut source, &mut ds, |_| {});
        let why = summary.ended_by.clone().unwrap_or_default();
        assert!(
            why.contains("the action source panicked: injected policy failure"),
            "{why:?}"
        );
        assert_eq!(summary.episodes.len(), kept, "{on_fault:?}");
        if let Some(ep) = summary.episodes.first() {
            assert!(
                ep.end - ep.start >= 4,
                "frames before the panic are kept: {ep:?}"
            );
        }
        let s = rig.follower_state();
        assert_arm_stopped(&s, stops_before);
        assert_hand_held(&s);
        assert_eq!(
            fingereye_hw::safety::stop_cause(),
            None,
            "a served panic is cleared"
        );
        drop(ds);
        assert!(fingereye_data::validate(&dir).problems.is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn an_environment_dropped_mid_run_stops_the_arm_and_holds_the_hand() {
    // An error return (`?`) or an unwind out of the loop skips its end; the drop still runs.
    let _turn = ONE_RIG_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let rig = rig();
    let stops_before = rig.follower_state().arm_stops.unwrap_or(0);
    let mut hand = rig.follower_hand().expect("hand");
    let mut arm = rig.follower_arm().expect("arm").expect("arm");
    let env = RigEnv::new(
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
    catch_mid_motion(&rig.follower_bus);
    let before = rig.follower_state();
    assert!(before.hand_goal_error_ticks >= 300, "{before}");
    let unwound = std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
        let _env = env;
        panic!("an error deep in a command");
    }));
    assert!(unwound.is_err());
    let s = rig.follower_state();
    assert_arm_stopped(&s, stops_before);
    assert_hand_held(&s);
}

#[test]
fn a_hand_configured_limp_goes_limp_when_the_loop_ends() {
    let _turn = ONE_RIG_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let rig = rig();
    let modules = rig.sensing().expect("sensing").module_names().to_vec();
    let cfg = LoopConfig::default();
    let dir = temp_dir("limp");
    let spec = rig_dataset_spec("coin_standing", &cfg, &rig.feeds(), &modules, &rig_joints())
        .expect("spec");
    let mut ds = Dataset::create(&dir, &spec).expect("dataset");
    let mut hand = LeapHand::new(
        rig.follower_bus.clone(),
        LeapConfig {
            timeout_ms: 5,
            retries: 1,
            on_stop: FailurePolicy::Limp,
            ..LeapConfig::default()
        },
    )
    .expect("hand");
    hand.initialize().expect("initialised");
    let stops_before = rig.follower_state().arm_stops.unwrap_or(0);
    let mut source = LeaderSource(rig.teleop_actions().expect("teleop"));
    let summary = run_with(&rig, &mut hand, cfg, &mut source, &mut ds, |rig| {
        // The loop's own end has already made the rig safe: the environment's drop adds nothing.
        let s = rig.follower_state();
        assert_eq!(s.hand_torque_on, 0, "{s}");
    });
    assert_eq!(summary.ended_by, None);
    assert_eq!(
        summary.episodes.len(),
        1,
        "the tick limit saves the open episode"
    );
    let s = rig.follower_state();
    assert_arm_stopped(&s, stops_before);
    assert_eq!(s.hand_torque_on, 0, "limp: torque off on every servo: {s}");
    drop(ds);
    let _ = std::fs::remove_dir_all(&dir);
}

/// The fake rig's joints: its xArm7, then its LEAP Hand.
fn rig_joints() -> fingereye_control::JointLayout {
    fingereye_control::JointLayout::new([
        fingereye_control::JointGroup::xarm7(),
        fingereye_control::JointGroup::leap_hand(),
    ])
}
