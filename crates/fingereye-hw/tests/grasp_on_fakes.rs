//! The control crate's delicate-grasp controller driving the LEAP Hand driver (over the emulated
//! Dynamixel bus) and the xArm client (over the fake controller): the traits fit end to end.

use std::time::Duration;

use fingereye_control::{
    leap_fingers, Clock, DelicateGrasp, DelicateGraspConfig, GraspOutcome, PlateReading,
    PlateStream, SimClock, StopPolicy,
};
use fingereye_hw::dxl::fake::{addr, FakeBus};
use fingereye_hw::dxl::leap::{LeapConfig, LeapHand};
use fingereye_hw::xarm::client::Mode;
use fingereye_hw::xarm::fake::FakeXArm;
use fingereye_hw::xarm::report::NORMAL_LEN;
use fingereye_hw::xarm::XArm;
use fingereye_sense::OnsetPresets;

/// Press depth from the fake servos: 10 mm per rad of joint travel past a contact angle.
struct TouchStream {
    bus: FakeBus,
    clock: SimClock,
    seq: u64,
}

impl TouchStream {
    fn joint(&self, id: u8) -> f64 {
        let st = self.bus.state();
        let t = &st.servos[usize::from(id)].table;
        let p = addr::PRESENT_POSITION;
        let ticks = i32::from_le_bytes([t[p], t[p + 1], t[p + 2], t[p + 3]]);
        f64::from(ticks) * std::f64::consts::TAU / 4096.0 - std::f64::consts::PI
    }
}

impl PlateStream for TouchStream {
    fn module_count(&self) -> usize {
        2
    }
    fn latest(
        &mut self,
        module: usize,
    ) -> Result<Option<PlateReading>, fingereye_control::DeviceError> {
        self.seq += 1;
        // Module 0 senses the thumb (joint 12), module 1 the index (joint 1).
        let (q, contact) = if module == 0 {
            (self.joint(12), 0.2)
        } else {
            (self.joint(1), 0.3)
        };
        Ok(Some(PlateReading {
            seq: self.seq,
            timestamp_ns: self.clock.now_ns(),
            press_depth_m: Some(((q - contact) * 0.01).max(0.0)),
        }))
    }
}

#[test]
fn delicate_grasp_runs_on_the_fake_hand_and_arm() {
    let bus = FakeBus::leap();
    let mut hand = LeapHand::new(
        bus.clone(),
        LeapConfig {
            timeout_ms: 2,
            ..LeapConfig::default()
        },
    )
    .expect("config");
    hand.initialize().expect("initialize");

    let fake_arm = FakeXArm::start(NORMAL_LEN, Duration::from_millis(5)).expect("fake arm");
    let mut arm = XArm::connect(fake_arm.config()).expect("connect");
    arm.prepare(Mode::CartesianVelocity).expect("velocity mode");

    let presets = OnsetPresets::builtin();
    let egg = presets.get("eggshell").expect("preset");
    let mut target = vec![0.0; 16];
    target[1] = 0.5; // index MCP flexion
    target[12] = 0.5; // thumb base
    let mut cfg = DelicateGraspConfig::new(
        vec![0.0; 16],
        target,
        leap_fingers(),
        StopPolicy::PerFinger,
        egg,
    );
    cfg.lift_duration_s = 0.2;

    let clock = SimClock::new(0);
    let mut stream = TouchStream {
        bus: bus.clone(),
        clock: clock.clone(),
        seq: 0,
    };
    let report = DelicateGrasp::new(cfg)
        .expect("grasp config")
        .run(&mut hand, &mut arm, &mut stream, &mut clock.clone())
        .expect("grasp runs");
    assert_eq!(report.outcome, GraspOutcome::Lifted);
    let thumb = &report.fingers[0];
    let index = &report.fingers[1];
    let (ts, is) = (
        thumb.stop_frame.expect("thumb stopped"),
        index.stop_frame.expect("index stopped"),
    );
    // 0.5 rad over the eggshell's 20 frames is 0.025 rad (0.25 mm of press) per frame: the thumb
    // touches at 0.2 rad (frame 8) and its press first exceeds the 0.05 mm threshold at frame 9; the
    // index touches at 0.3 rad (frame 12) and exceeds it at frame 13. A finger stops on the frame its
    // servo reading crosses or, the reading lagging the command by one tick, the frame after.
    assert!(
        (9..=10).contains(&ts),
        "thumb stopped at frame {ts}, crossing at 9"
    );
    assert!(
        (13..=14).contains(&is),
        "index stopped at frame {is}, crossing at 13"
    );
    // The hand holds the stopped thumb short of its target; the arm lifted at +z 30 mm/s, then
    // got a zero velocity.
    let q12 = stream.joint(12);
    assert!(q12 > 0.2 && q12 < 0.5, "thumb at {q12}");
    let st = fake_arm.state();
    let vz: Vec<f32> = st
        .log
        .iter()
        .filter(|(r, _)| *r == fingereye_hw::xarm::protocol::reg::VC_SET_CARTV)
        .map(|(_, p)| f32::from_le_bytes([p[8], p[9], p[10], p[11]]))
        .collect();
    assert!(vz.contains(&30.0), "{vz:?}");
    assert_eq!(vz.last(), Some(&0.0));
}
