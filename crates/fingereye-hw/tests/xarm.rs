//! The xArm client against the fake controller on loopback.

use std::time::Duration;

use fingereye_control::Arm;
use fingereye_hw::xarm::client::{ArmState, Mode};
use fingereye_hw::xarm::fake::FakeXArm;
use fingereye_hw::xarm::protocol::reg;
use fingereye_hw::xarm::report::{COMMON_LEN, NORMAL_LEN};
use fingereye_hw::xarm::{XArm, XArmError};

fn fake() -> FakeXArm {
    FakeXArm::start(NORMAL_LEN, Duration::from_millis(5)).expect("fake starts")
}

#[test]
fn every_command_round_trips() {
    let f = fake();
    let mut arm = XArm::connect(f.config()).expect("connect");
    arm.clean_error().expect("clean error");
    arm.clean_warn().expect("clean warn");
    arm.motion_enable(true).expect("enable");
    assert!(f.state().enabled);
    arm.set_mode(Mode::Position).expect("mode 0");
    arm.set_state(ArmState::Start).expect("start");
    assert_eq!(arm.get_state().expect("state"), 0);
    assert_eq!(arm.error_warn().expect("codes"), (0, 0));

    let target = [0.1, 0.2, -0.1, 0.8, 0.0, 0.5, 0.3];
    arm.move_joints(&target, 0.2, 0.5).expect("move joints");
    let q = arm.joint_positions().expect("joints");
    for j in 0..7 {
        assert!(
            (q[j] - target[j]).abs() < 1e-6,
            "joint {j}: {} vs {}",
            q[j],
            target[j]
        );
    }
    // The move went out as 10 little-endian fp32: joints, speed, acc, time.
    {
        let s = f.state();
        let (r, p) = s
            .log
            .iter()
            .rev()
            .find(|(r, _)| *r == reg::MOVE_JOINT)
            .expect("logged");
        assert_eq!((*r, p.len()), (reg::MOVE_JOINT, 40));
        assert_eq!(f32::from_le_bytes([p[28], p[29], p[30], p[31]]), 0.2);
    }

    arm.set_mode(Mode::Servo).expect("mode 1");
    arm.set_state(ArmState::Start).expect("start");
    let mut t = target;
    for _ in 0..5 {
        t[0] += 0.04;
        arm.servo_joints(&t).expect("servo step");
    }
    assert!((arm.joint_positions().expect("joints")[0] - t[0]).abs() < 1e-6);

    arm.prepare(Mode::CartesianVelocity).expect("mode 5");
    let (p0, rpy) = arm.tcp_pose().expect("pose");
    assert!((p0[0] - 0.4).abs() < 1e-6 && (rpy[0] - std::f64::consts::PI).abs() < 1e-6);
    arm.command_velocity(nalgebra::Vector3::new(0.02, 0.0, -0.01))
        .expect("velocity");
    let (v, dur) = f.state().last_cart_velocity.expect("velocity received");
    // Wire units: mm/s, with the configured duration.
    assert_eq!((v[0], v[2], dur), (20.0, -10.0, 0.15));
    // The velocity is held for its duration (then the controller stops): after waiting past it the
    // TCP has moved by velocity × duration, and no further.
    std::thread::sleep(std::time::Duration::from_millis(250));
    let (p1, _) = arm.tcp_pose().expect("pose");
    assert!((p1[0] - (p0[0] + 0.02 * 0.15)).abs() < 1e-6, "{p1:?}");
    assert!((p1[2] - (p0[2] - 0.01 * 0.15)).abs() < 1e-6, "{p1:?}");
    Arm::stop(&mut arm).expect("zero velocity");
    assert_eq!(f.state().last_cart_velocity.map(|v| v.0), Some([0.0; 6]));
    arm.stop_arm().expect("stop");
    assert_eq!(f.state().state, 4);
}

#[test]
fn commands_outside_limits_are_refused_and_not_sent() {
    let f = fake();
    let mut arm = XArm::connect(f.config()).expect("connect");
    arm.prepare(Mode::Position).expect("prepare");
    let sent = f.state().log.len();
    let mut bad = [0.0; 7];
    bad[3] = -1.0; // joint 4 lower limit −0.19198
    let e = arm.move_joints(&bad, 0.1, 0.5).expect_err("joint limit");
    assert!(
        matches!(e, XArmError::Limit(ref m) if m.contains("joint 4")),
        "{e}"
    );
    let e = arm
        .move_joints(&[0.0; 7], 1.0, 0.5)
        .expect_err("speed limit");
    assert!(e.to_string().contains("joint speed"), "{e}");
    let e = arm.move_joints(&[f64::NAN; 7], 0.1, 0.5).expect_err("NaN");
    assert!(matches!(e, XArmError::Limit(_)));
    assert_eq!(f.state().log.len(), sent, "nothing was sent");

    arm.prepare(Mode::Servo).expect("servo");
    let q = arm.joint_positions().expect("joints");
    let mut t = q;
    t[1] += 0.2; // > max_servo_step_rad 0.05
    let e = arm.servo_joints(&t).expect_err("servo step");
    assert!(e.to_string().contains("servo step"), "{e}");

    arm.prepare(Mode::CartesianVelocity).expect("velocity mode");
    let e = arm
        .cartesian_velocity([0.1, 0.0, 0.0], [0.0; 3])
        .expect_err("too fast");
    assert!(e.to_string().contains("linear speed"), "{e}");
    // Workspace: the fake starts at z = 0.3; the box floor is 0.05. Put the TCP near the floor.
    f.state().tcp_m[2] = 0.052;
    let e = arm
        .cartesian_velocity([0.0, 0.0, -0.025], [0.0; 3])
        .expect_err("below the box");
    assert!(e.to_string().contains("workspace"), "{e}");
    // Moving up (back into the box) is allowed.
    arm.cartesian_velocity([0.0, 0.0, 0.025], [0.0; 3])
        .expect("up is fine");
    assert!(f.state().last_cart_velocity.is_some());
}

#[test]
fn velocity_is_scaled_only_when_configured() {
    let f = fake();
    let mut cfg = f.config();
    cfg.clamp_cartesian_velocity = true;
    let mut arm = XArm::connect(cfg).expect("connect");
    arm.prepare(Mode::CartesianVelocity).expect("prepare");
    arm.cartesian_velocity([0.3, 0.0, 0.4], [0.0; 3])
        .expect("scaled");
    let (v, _) = f.state().last_cart_velocity.expect("sent");
    let n = (v[0] * v[0] + v[2] * v[2]).sqrt();
    assert!((n - 30.0).abs() < 1e-3, "scaled to 30 mm/s, got {n}");
}

#[test]
fn injected_error_code_stops_the_arm() {
    let f = fake();
    let mut arm = XArm::connect(f.config()).expect("connect");
    arm.prepare(Mode::CartesianVelocity).expect("prepare");
    f.inject_codes(22, 0);
    let e = arm
        .command_velocity(nalgebra::Vector3::new(0.0, 0.01, 0.0))
        .expect_err("error code");
    assert!(
        e.is_safety_stop(),
        "a controller error is a safety stop: {e:?}"
    );
    match e.cause().downcast_ref::<XArmError>() {
        Some(XArmError::Controller {
            error_code,
            warn_code,
            stop_sent,
            ..
        }) => assert_eq!((*error_code, *warn_code, *stop_sent), (22, 0, true)),
        other => panic!("unexpected {other:?}"),
    }
    assert!(e.to_string().contains("error code 22"), "{e}");
    assert_eq!(f.state().state, 4, "stop was sent");
    assert_eq!(f.state().stops, 1);
    // Recovery: clear and restart.
    arm.prepare(Mode::CartesianVelocity).expect("recovered");
    // A warning alone stops the arm too.
    f.inject_codes(0, 11);
    let e = arm
        .get_state()
        .map(|_| ())
        .and_then(|_| arm.motion_enable(true))
        .expect_err("warning");
    assert!(
        matches!(e, XArmError::Controller { warn_code: 11, .. }),
        "{e}"
    );
    assert_eq!(f.state().stops, 2);
}

#[test]
fn report_stream_parses_and_codes_stop_the_arm() {
    let f = fake();
    let mut arm = XArm::connect(f.config()).expect("connect");
    arm.connect_reports().expect("reports");
    let r = arm.next_report().expect("a frame");
    assert_eq!(r.size, NORMAL_LEN);
    assert_eq!(r.error_code, Some(0));
    assert!((r.tcp_position_m[2] - 0.3).abs() < 1e-6);
    f.inject_codes(31, 0);
    let mut seen = None;
    for _ in 0..50 {
        match arm.next_report() {
            Ok(_) => continue,
            Err(e) => {
                seen = Some(e);
                break;
            }
        }
    }
    let e = seen.expect("the code shows in a report");
    assert!(
        matches!(e, XArmError::Controller { error_code: 31, ref seen_on, stop_sent: true, .. } if seen_on == "report"),
        "{e}"
    );
    assert_eq!(f.state().state, 4);
}

#[test]
fn dropped_connection_and_short_frame_are_errors() {
    let f = fake();
    let mut arm = XArm::connect(f.config()).expect("connect");
    f.state().drop_after = Some(1);
    arm.get_state().expect("one more answer");
    let e = arm.get_state().expect_err("dropped");
    assert!(
        matches!(e, XArmError::Disconnected(_) | XArmError::Io { .. }),
        "{e}"
    );
    arm.reconnect().expect("reconnect");
    assert_eq!(arm.get_state().expect("answers again"), 4);
    f.state().truncate_next = true;
    let e = arm.joint_positions().expect_err("short frame");
    assert!(
        matches!(e, XArmError::Disconnected(_) | XArmError::Io { .. }),
        "{e}"
    );
    // The next request reconnects by itself.
    assert_eq!(arm.get_state().expect("reconnected"), 4);
    // A controller that closes without answering is seen as the close itself, not waited out to the
    // socket's read timeout (which would come back as an I/O error of kind TimedOut / WouldBlock).
    f.state().drop_after = Some(0);
    let e = arm.get_state().expect_err("closed without an answer");
    let timed_out = matches!(
        &e,
        XArmError::Io { source, .. }
            if matches!(source.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock)
    );
    assert!(
        !timed_out && matches!(e, XArmError::Disconnected(_) | XArmError::Io { .. }),
        "{e}"
    );
}

#[test]
fn real_report_port_frames_have_no_codes() {
    let f = FakeXArm::start(COMMON_LEN, Duration::from_millis(5)).expect("fake starts");
    let mut arm = XArm::connect(f.config()).expect("connect");
    arm.connect_reports().expect("reports");
    let r = arm.next_report().expect("a frame");
    assert_eq!((r.size, r.error_code, r.state), (COMMON_LEN, None, 4));
    assert!((r.joints_rad[3] - 0.44).abs() < 1e-6);
}
