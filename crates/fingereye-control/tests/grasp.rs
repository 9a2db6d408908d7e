//! The delicate-grasp controller against the simulated world, on simulated time.
//!
//! The scene: a 6-joint hand, thumb (joints 0, 1) and index (2, 3) sensed by modules 0 and 1, an
//! unsensed middle finger (4) and a joint in no finger (5); eggshell preset (0.05 mm, 20 frames,
//! 0.02 s). The thumb tip moves 0.5 mm per frame and touches its object at 3.1 mm, the index 0.6 mm
//! per frame and touches at 5.0 mm; objects 300 N/m, breaking above 0.15 N; plate 736 N/m.

#![allow(clippy::unwrap_used)] // test helpers fail loudly on unexpected errors

use fingereye_control::sim::{DelayOnce, SimConfig, SimFinger, SimObject, SimWorld};
use fingereye_control::{
    Clock, ControlError, DelicateGrasp, DelicateGraspConfig, FingerConfig, GraspOutcome,
    GraspReport, PlateReading, PlateStream, SimClock, StopHold, StopPolicy,
};
use fingereye_sense::{OnsetConfig, OnsetPresets};

const N: u32 = 20;
const DT_NS: u64 = 20_000_000;
const K_OBJ: f64 = 300.0;
const K_PLATE: f64 = 736.0;
const BREAK_N: f64 = 0.15;
const THR_M: f64 = 0.05e-3;

fn target() -> Vec<f64> {
    // Joint-space distances: thumb 0.2 rad, index 0.3 rad.
    vec![0.16, 0.12, 0.0, 0.3, 0.25, 0.1]
}

fn interp(frame: u32) -> Vec<f64> {
    let r = (f64::from(frame) / f64::from(N)).min(1.0);
    target().iter().map(|t| r * t).collect()
}

/// The known answer: the first frame at which the plate deflection
/// (travel − contact)·k_obj/(k_obj + k_plate) exceeds the threshold.
fn true_crossing(mm_per_frame: f64, contact_mm: f64) -> u32 {
    (0..=N)
        .find(|&k| {
            let pen = (mm_per_frame * f64::from(k) - contact_mm) * 1e-3;
            pen * K_OBJ / (K_OBJ + K_PLATE) > THR_M
        })
        .unwrap()
}

fn object(contact_at_m: f64) -> Option<SimObject> {
    Some(SimObject {
        contact_at_m,
        stiffness_n_per_m: K_OBJ,
        break_force_n: BREAK_N,
    })
}

fn sim_config(objects: bool) -> SimConfig {
    let finger = |joints: Vec<usize>, module, lever_arm_m, contact: Option<f64>| SimFinger {
        joints,
        module,
        lever_arm_m,
        object: contact.filter(|_| objects).and_then(object),
    };
    let mut cfg = SimConfig::new(
        vec![0.0; 6],
        target(),
        vec![
            finger(vec![0, 1], Some(0), 0.05, Some(3.1e-3)),
            finger(vec![2, 3], Some(1), 0.04, Some(5.0e-3)),
            finger(vec![4], None, 0.03, None), // touches nothing
        ],
    );
    cfg.seed = 11;
    cfg
}

fn grasp_config(policy: StopPolicy) -> DelicateGraspConfig {
    let presets = OnsetPresets::builtin();
    let egg = presets.get("eggshell").unwrap();
    let finger = |name: &str, joints: Vec<usize>, module| FingerConfig {
        name: name.into(),
        joints,
        module,
        onset: None,
    };
    let cfg = DelicateGraspConfig::new(
        vec![0.0; 6],
        target(),
        vec![
            finger("thumb", vec![0, 1], Some(0)),
            finger("index", vec![2, 3], Some(1)),
            finger("middle", vec![4], None),
        ],
        policy,
        egg,
    );
    assert_eq!((cfg.total_frames, cfg.control_dt_s), (N, 0.02));
    assert_eq!(cfg.fingers[0].onset.unwrap().threshold_m, THR_M);
    cfg
}

fn run(
    sim: SimConfig,
    cfg: DelicateGraspConfig,
) -> (Result<GraspReport, ControlError>, SimWorld, SimClock) {
    let clock = SimClock::new(0);
    let world = SimWorld::new(sim, Box::new(clock.clone())).unwrap();
    let (mut hand, mut arm, mut stream) = (world.hand(), world.arm(), world.stream());
    let mut c = clock.clone();
    let r = DelicateGrasp::new(cfg)
        .unwrap()
        .run(&mut hand, &mut arm, &mut stream, &mut c);
    (r, world, clock)
}

fn assert_joints(got: &[f64], want: &[(usize, u32)]) {
    for &(j, frame) in want {
        assert!(
            (got[j] - interp(frame)[j]).abs() < 1e-12,
            "joint {j}: {} vs frame {frame}: {}",
            got[j],
            interp(frame)[j]
        );
    }
}

#[test]
fn per_finger_stops_each_finger_at_its_own_onset_then_lifts() {
    let (thumb_true, index_true) = (true_crossing(0.5, 3.1), true_crossing(0.6, 5.0));
    assert_eq!((thumb_true, index_true), (7, 9), "the scene's arithmetic");
    let sim = sim_config(true);
    assert_eq!(sim.crossing_frame(0, THR_M, N), Some(thumb_true));
    assert_eq!(sim.crossing_frame(1, THR_M, N), Some(index_true));

    let (r, world, _) = run(sim, grasp_config(StopPolicy::PerFinger));
    let rep = r.unwrap();
    assert_eq!(rep.outcome, GraspOutcome::Lifted);
    let [thumb, index, middle] = &rep.fingers[..] else {
        panic!()
    };
    let (ts, is) = (thumb.stop_frame.unwrap(), index.stop_frame.unwrap());
    assert!(
        ts >= thumb_true && ts <= thumb_true + 1,
        "thumb stopped at {ts}"
    );
    assert!(
        is >= index_true && is <= index_true + 1,
        "index stopped at {is}"
    );
    // The onset frame is the detector's frame index = the tick after the pressing command.
    assert_eq!(thumb.onset.unwrap().frame, u64::from(ts) + 1);
    assert!(thumb.press_depth_at_detection_m.unwrap() > THR_M);
    // The unsensed middle finger and the free joint closed until the last sensed finger stopped.
    assert_eq!(middle.stop_frame, Some(is));
    assert_joints(
        &world.joints(),
        &[(0, ts), (1, ts), (2, is), (3, is), (4, is), (5, is)],
    );
    // While the thumb held, the index kept closing (trace rows are ticks = frames here).
    for k in (ts as usize + 1)..=(is as usize) {
        assert_eq!(thumb.command_ratio[k], f64::from(ts) / f64::from(N));
        assert_eq!(index.command_ratio[k], k as f64 / f64::from(N));
    }
    assert!(!world.any_broken(), "max force {} N", world.max_force_n());
    assert!(world.max_force_n() > 0.01, "it did press");

    // Lift: 0.03 m/s for 2 s, ± one tick.
    let z = world.arm_position_m();
    assert!((z.z - 0.06).abs() <= 0.03 * 0.02 + 1e-12, "lifted {z:?}");
    assert!(z.x.abs() < 1e-15 && z.y.abs() < 1e-15);
    assert_eq!(world.arm_velocity_mps().norm(), 0.0);
    assert_eq!(world.arm_calls(), (100, 1));
    assert_eq!((rep.lift_ticks, rep.closing_ticks), (100, is + 2));
    assert!((rep.lift_distance_m - 0.06).abs() < 1e-12);
    let close = rep.closing_stats;
    assert_eq!(
        (close.ticks, close.overruns, close.skipped_ticks),
        (u64::from(is) + 2, 0, 0)
    );
    let lift = rep.lift_stats.unwrap();
    assert_eq!(
        (lift.ticks, lift.overruns, lift.lateness_max_s),
        (100, 0, 0.0)
    );
    // Every closing tick has its row, the deciding one included, then the lift's.
    assert_eq!(rep.time_s.len(), (is + 2 + 100) as usize);
    // The report serialises (for --json); NaN press depths become null.
    let json = serde_json::to_string(&rep).unwrap();
    assert!(json.contains("\"outcome\":\"lifted\"") && json.contains("\"policy\":\"per-finger\""));
}

#[test]
fn any_stops_everything_at_the_first_onset_and_all_waits_for_the_last() {
    let (r, world, _) = run(sim_config(true), grasp_config(StopPolicy::Any));
    let rep = r.unwrap();
    assert_eq!(rep.outcome, GraspOutcome::Lifted);
    let stops: Vec<_> = rep.fingers.iter().map(|f| f.stop_frame).collect();
    assert_eq!(stops, [Some(7); 3]);
    assert!(rep.fingers[1].onset.is_none(), "the index never touched");
    assert_joints(&world.joints(), &(0..6).map(|j| (j, 7)).collect::<Vec<_>>());
    assert!(!world.any_broken());

    // All: the thumb keeps pressing until the index touches, and its object breaks (0.30 N).
    let (r, world, _) = run(sim_config(true), grasp_config(StopPolicy::All));
    let rep = r.unwrap();
    assert_eq!(rep.outcome, GraspOutcome::Lifted);
    let stops: Vec<_> = rep.fingers.iter().map(|f| f.stop_frame).collect();
    assert_eq!(stops, [Some(9); 3]);
    assert_eq!(
        rep.fingers[0].onset.unwrap().frame,
        8,
        "thumb onset seen at tick 8"
    );
    assert_joints(&world.joints(), &(0..6).map(|j| (j, 9)).collect::<Vec<_>>());
    assert!(world.finger(0).broken && !world.finger(1).broken);
}

#[test]
fn an_injected_delay_costs_exactly_one_skipped_tick_and_the_grid_holds() {
    let mut sim = sim_config(true);
    // Tick 5's sensor read takes 30 ms: the tick ends at 130 ms, past the 120 ms deadline.
    sim.delay_once = Some(DelayOnce {
        at_s: 0.1,
        delay_s: 0.03,
    });
    let (r, world, _) = run(sim, grasp_config(StopPolicy::PerFinger));
    let rep = r.unwrap();
    let s = rep.closing_stats;
    assert_eq!((s.overruns, s.skipped_ticks), (1, 1));
    assert!((s.work_max_s - 0.03).abs() < 1e-12, "{s:?}");
    let ms: Vec<u64> = rep
        .time_s
        .iter()
        .map(|t| (t * 1e3).round() as u64)
        .collect();
    for (k, &t) in ms.iter().enumerate() {
        // Closing rows are ticks 0..=10 (10 decides that every finger has stopped), then the lift's;
        // from row 6 on every tick starts one period later than its index says.
        let want = match k {
            0..=5 => 20 * k,
            _ => 20 * (k + 1),
        } as u64;
        assert_eq!(t, want, "tick {k} started at {t} ms");
    }
    // A skipped tick delays the motion; it does not enlarge a step.
    let stops: Vec<_> = rep.fingers.iter().map(|f| f.stop_frame).collect();
    assert_eq!(stops, [Some(7), Some(9), Some(9)]);
    let l = rep.lift_stats.unwrap();
    assert_eq!((l.ticks, l.overruns, l.skipped_ticks), (100, 0, 0));
    assert!(!world.any_broken());
}

#[test]
fn a_stalled_sensor_freezes_the_hand_and_stops_the_arm_with_a_clear_error() {
    let mut sim = sim_config(true);
    sim.stop_after_frame = Some(1); // frames 0 and 1 (t = 0, 20 ms), then nothing
    let (r, world, clock) = run(sim, grasp_config(StopPolicy::PerFinger));
    let e = r.unwrap_err();
    let ControlError::SensorStalled {
        module,
        ref finger,
        last_frame_age_s,
        timeout_s,
    } = e
    else {
        panic!("{e}")
    };
    assert_eq!((module, finger.as_str(), timeout_s), (0, "thumb", 0.1));
    // Last new frame at tick 1; ticks 2..6 are within 0.1 s; tick 7 (140 ms) is 0.12 s later.
    assert!((last_frame_age_s - 0.12).abs() < 1e-9, "{last_frame_age_s}");
    assert_eq!(clock.now_ns(), 7 * DT_NS);
    assert!(
        clock.now_ns() - DT_NS <= 100_000_000 + DT_NS, // the last frame was at tick 1
        "within timeout + one tick"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("module 0 (finger `thumb`) delivered no new frame for 0.120 s")
            && msg.contains("hand frozen"),
        "{msg}"
    );
    // Frozen at frame 6, the last command; the safe stop re-sent it (7 commands + 1).
    assert_joints(&world.joints(), &(0..6).map(|j| (j, 6)).collect::<Vec<_>>());
    assert_eq!(world.hand_commands(), 8);
    assert_eq!(world.arm_calls(), (0, 1));
    assert_eq!(world.arm_position_m().norm(), 0.0);

    // Stalling during the lift stops the arm too: frames end at 30 (tick 30), the lift ran from
    // tick 11 (after the deciding tick 10), the stall shows at tick 36.
    let mut sim = sim_config(true);
    sim.stop_after_frame = Some(30);
    let (r, world, _) = run(sim, grasp_config(StopPolicy::PerFinger));
    assert!(matches!(r, Err(ControlError::SensorStalled { .. })));
    let (vel_cmds, stops) = world.arm_calls();
    assert_eq!((vel_cmds, stops), (25, 1));
    let z = world.arm_position_m().z;
    assert!((z - 0.03 * 25.0 * 0.02).abs() < 1e-12, "{z}");
    assert_eq!(world.arm_velocity_mps().norm(), 0.0);
}

#[test]
fn invalid_frames_beyond_the_timeout_stop_the_grasp() {
    struct Blind(u64, SimClock);
    impl PlateStream for Blind {
        fn module_count(&self) -> usize {
            2
        }
        fn latest(
            &mut self,
            _: usize,
        ) -> Result<Option<PlateReading>, fingereye_control::DeviceError> {
            self.0 += 1;
            Ok(Some(PlateReading {
                seq: self.0,
                timestamp_ns: self.1.now_ns(),
                // Reads 1–4 (ticks 0 and 1) are valid, then none.
                press_depth_m: if self.0 < 5 { Some(0.0) } else { None },
            }))
        }
    }
    let clock = SimClock::new(0);
    let world = SimWorld::new(sim_config(true), Box::new(clock.clone())).unwrap();
    let mut stream = Blind(0, clock.clone());
    let r = DelicateGrasp::new(grasp_config(StopPolicy::PerFinger))
        .unwrap()
        .run(
            &mut world.hand(),
            &mut world.arm(),
            &mut stream,
            &mut clock.clone(),
        );
    // Module 0 was last valid at tick 1 (20 ms): 0.12 s at tick 7, the first over the timeout.
    let e = r.unwrap_err();
    assert!(
        matches!(e, ControlError::SensorInvalid { module: 0, invalid_for_s, .. } if (invalid_for_s - 0.12).abs() < 1e-9),
        "{e}"
    );
    assert_eq!(world.arm_calls(), (0, 1));
}

#[test]
fn no_contact_ends_after_the_hold_frames_without_lifting() {
    let (r, world, _) = run(sim_config(false), grasp_config(StopPolicy::PerFinger));
    let rep = r.unwrap();
    assert_eq!(rep.outcome, GraspOutcome::NoContact);
    // Frames 0..=70 commanded (target from frame 20 on, held 50 frames), tick 71 gives up.
    assert_eq!(rep.closing_ticks, N + 50 + 2);
    assert_eq!(world.hand_commands(), u64::from(N + 50 + 1));
    assert_joints(&world.joints(), &(0..6).map(|j| (j, N)).collect::<Vec<_>>());
    assert!(rep
        .fingers
        .iter()
        .all(|f| f.stop_frame.is_none() && f.onset.is_none()));
    assert_eq!((rep.lift_ticks, rep.lift_stats), (0, None));
    assert_eq!(world.arm_calls(), (0, 0));

    // Only the thumb has an object: under `all` the hand waits for the index, then gives up.
    let mut sim = sim_config(true);
    sim.fingers[1].object = None;
    let (r, world, _) = run(sim, grasp_config(StopPolicy::All));
    let rep = r.unwrap();
    assert_eq!(rep.outcome, GraspOutcome::PartialContact);
    assert_eq!(world.arm_calls(), (0, 0));
}

#[test]
fn without_the_onset_stop_the_same_object_breaks() {
    let mut cfg = grasp_config(StopPolicy::PerFinger);
    for f in cfg.fingers.iter_mut().filter(|f| f.module.is_some()) {
        f.onset = Some(OnsetConfig::new(1.0)); // a metre: never reached
    }
    let (r, world, _) = run(sim_config(true), cfg);
    assert_eq!(r.unwrap().outcome, GraspOutcome::NoContact);
    assert!(world.finger(0).broken && world.finger(1).broken);
    // At the target the thumb presses 6.9 mm: 6.9e-3·300·736/1036 N.
    let want = 6.9e-3 * K_OBJ * K_PLATE / (K_OBJ + K_PLATE);
    assert!((world.finger(0).max_force_n - want).abs() < 1e-9);
}

#[test]
fn sensor_latency_delays_the_stop_by_whole_frames() {
    let mut sim = sim_config(true);
    sim.latency_frames = 2;
    let (r, _, _) = run(sim, grasp_config(StopPolicy::PerFinger));
    let stops: Vec<_> = r.unwrap().fingers.iter().map(|f| f.stop_frame).collect();
    assert_eq!(stops, [Some(9), Some(11), Some(11)]);
}

#[test]
fn configuration_and_hardware_mismatches_are_rejected() {
    let check = |f: &dyn Fn(&mut DelicateGraspConfig), want: &str| {
        let mut cfg = grasp_config(StopPolicy::PerFinger);
        f(&mut cfg);
        let e = DelicateGrasp::new(cfg).unwrap_err().to_string();
        assert!(e.contains(want), "{e}");
    };
    check(
        &|c| c.fingers[1].joints = vec![1, 2],
        "fingers[1].joints` = 1",
    );
    check(&|c| c.fingers[1].joints = vec![9], "out of range");
    check(&|c| c.fingers[1].module = Some(0), "fingers[1].module");
    check(&|c| c.fingers[0].onset = None, "fingers[0].onset");
    check(&|c| c.sensor_timeout_s = 0.01, "sensor_timeout_s");
    check(
        &|c| {
            c.target.pop();
        },
        "`target`",
    );
    check(
        &|c| c.fingers.iter_mut().for_each(|f| f.module = None),
        "at least one finger",
    );
    check(
        &|c| c.fingers[0].onset = Some(OnsetConfig::new(-1.0)),
        "threshold_m",
    );
    check(
        &|c| c.joint_limits = Some(vec![[0.0, 1.0]; 5]),
        "joint_limits",
    );

    // The hand must start at the initial pose.
    let mut sim = sim_config(true);
    sim.initial[3] = 0.2;
    let (r, world, _) = run(sim, grasp_config(StopPolicy::PerFinger));
    let e = r.unwrap_err();
    assert!(
        matches!(e, ControlError::NotAtInitialPose { joint: 3, .. }),
        "{e}"
    );
    assert_eq!(world.hand_commands(), 0);

    // Joint limits clamp the commands.
    let mut cfg = grasp_config(StopPolicy::PerFinger);
    let mut lim = vec![[-1.0, 1.0]; 6];
    lim[5] = [0.0, 0.02];
    cfg.joint_limits = Some(lim);
    let (r, world, _) = run(sim_config(true), cfg);
    r.unwrap();
    assert_eq!(world.joints()[5], 0.02);
}

/// A hand whose joints trail their commands by a fixed lag (a position servo's following error).
struct Lagging<H> {
    inner: H,
    lag_rad: f64,
}

impl<H: fingereye_control::Hand> fingereye_control::Hand for Lagging<H> {
    fn joint_count(&self) -> usize {
        self.inner.joint_count()
    }
    fn command_positions(
        &mut self,
        positions: &[f64],
    ) -> Result<(), fingereye_control::DeviceError> {
        self.inner.command_positions(positions)
    }
    fn read_positions(&mut self, out: &mut [f64]) -> Result<(), fingereye_control::DeviceError> {
        self.inner.read_positions(out)?;
        out.iter_mut().for_each(|q| *q -= self.lag_rad);
        Ok(())
    }
}

#[test]
fn a_stopped_finger_holds_its_measured_joints_or_by_choice_its_last_command() {
    let lag = 0.004;
    for hold in [StopHold::Measured, StopHold::LastCommand] {
        let clock = SimClock::new(0);
        let world = SimWorld::new(sim_config(true), Box::new(clock.clone())).unwrap();
        let mut hand = Lagging {
            inner: world.hand(),
            lag_rad: lag,
        };
        let (mut arm, mut stream, mut c) = (world.arm(), world.stream(), clock.clone());
        let mut cfg = grasp_config(StopPolicy::PerFinger);
        cfg.hold = hold;
        let rep = DelicateGrasp::new(cfg)
            .unwrap()
            .run(&mut hand, &mut arm, &mut stream, &mut c)
            .unwrap();
        assert_eq!(rep.outcome, GraspOutcome::Lifted);
        let (ts, is) = (
            rep.fingers[0].stop_frame.unwrap(),
            rep.fingers[1].stop_frame.unwrap(),
        );
        let got = world.joints();
        // Held where measured: the last command less the lag; else the last command itself.
        let shift = if hold == StopHold::Measured { lag } else { 0.0 };
        for (j, frame) in [(0, ts), (1, ts), (2, is), (3, is), (4, is), (5, is)] {
            assert!(
                (got[j] - (interp(frame)[j] - shift)).abs() < 1e-12,
                "{hold:?}, joint {j}: {} against frame {frame}'s {}",
                got[j],
                interp(frame)[j]
            );
        }
    }
}
