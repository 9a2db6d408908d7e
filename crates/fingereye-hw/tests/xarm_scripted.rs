//! The xArm client against a scripted controller on loopback that answers each request with bytes the
//! test chooses (late answers, wrong registers, state flags, short data), to pin what the client does
//! with each; the normal exchanges are in `xarm.rs` (fake controller) and `xarm_vendor_frames.rs`.

use std::io::{Read, Write};
use std::net::TcpListener;
use std::sync::{Arc, Mutex};

use fingereye_hw::xarm::client::ArmState;
use fingereye_hw::xarm::protocol::{
    decode_request, encode_response, put_f32s, reg, state_flag, Request,
};
use fingereye_hw::xarm::{XArm, XArmConfig, XArmError};

type Script = Box<dyn FnMut(&Request) -> Vec<u8> + Send>;

/// A controller that answers every request with what `script` returns; the requests it saw are logged.
fn scripted(script: Script) -> (XArmConfig, Arc<Mutex<Vec<Request>>>) {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
    let port = listener.local_addr().expect("addr").port();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let log = Arc::clone(&seen);
    std::thread::spawn(move || {
        let mut script = script;
        let Ok((mut s, _)) = listener.accept() else {
            return;
        };
        let mut buf = Vec::new();
        let mut chunk = [0u8; 512];
        loop {
            match decode_request(&buf) {
                Ok(Some((req, used))) => {
                    buf.drain(..used);
                    let reply = script(&req);
                    log.lock().expect("log").push(req);
                    if s.write_all(&reply).is_err() {
                        return;
                    }
                }
                Ok(None) => match s.read(&mut chunk) {
                    Ok(0) | Err(_) => return,
                    Ok(n) => buf.extend_from_slice(&chunk[..n]),
                },
                Err(_) => return,
            }
        }
    });
    let cfg = XArmConfig {
        host: "127.0.0.1".into(),
        command_port: port,
        io_timeout_ms: 2000,
        ..XArmConfig::default()
    };
    (cfg, seen)
}

fn joints_data(q: [f32; 7]) -> Vec<u8> {
    let mut d = Vec::new();
    put_f32s(&mut d, &q);
    d
}

#[test]
fn a_late_answer_to_an_earlier_request_is_skipped() {
    let q = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7];
    let (cfg, _) = scripted(Box::new(move |r| {
        // The answer to the previous transaction arrives first, then this one's.
        let mut out = encode_response(
            r.transaction_id.wrapping_sub(1),
            r.register,
            0,
            &joints_data([9.0; 7]),
        );
        out.extend(encode_response(
            r.transaction_id,
            r.register,
            0,
            &joints_data(q),
        ));
        out
    }));
    let mut arm = XArm::connect(cfg.clone()).expect("connect");
    assert_eq!(arm.config(), &cfg);
    let got = arm.joint_positions().expect("the late answer is skipped");
    for (g, w) in got.iter().zip(q) {
        assert_eq!(*g, f64::from(w));
    }
}

#[test]
fn an_answer_from_the_future_or_for_another_register_is_a_mismatch() {
    let (cfg, _) = scripted(Box::new(|r| {
        encode_response(r.transaction_id + 5, r.register, 0, &[4])
    }));
    let mut arm = XArm::connect(cfg).expect("connect");
    let e = arm.get_state().expect_err("a later transaction id");
    assert!(
        matches!(
            e,
            XArmError::Mismatch {
                register: reg::GET_STATE,
                tid: 1,
                got_tid: 6,
                ..
            }
        ),
        "{e}"
    );
    let (cfg, _) = scripted(Box::new(|r| {
        encode_response(r.transaction_id, reg::GET_ERROR, 0, &[0, 0])
    }));
    let mut arm = XArm::connect(cfg).expect("connect");
    let e = arm.get_state().expect_err("another register");
    assert!(
        matches!(
            e,
            XArmError::Mismatch {
                register: reg::GET_STATE,
                got_register: reg::GET_ERROR,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn the_not_ready_and_invalid_flags_are_read_from_each_answer() {
    let states = Arc::new(Mutex::new(vec![
        0u8,
        state_flag::NOT_READY,
        state_flag::NOT_READY | 0x01,
        0,
        state_flag::INVALID,
    ]));
    let s2 = Arc::clone(&states);
    let (cfg, _) = scripted(Box::new(move |r| {
        let st = s2.lock().expect("states").remove(0);
        encode_response(r.transaction_id, r.register, st, &[4])
    }));
    let mut arm = XArm::connect(cfg).expect("connect");
    let mut seen = Vec::new();
    for _ in 0..4 {
        arm.get_state().expect("answered");
        seen.push(arm.not_ready());
    }
    assert_eq!(seen, [false, true, true, false]);
    let e = arm.get_state().expect_err("invalid");
    assert!(matches!(e, XArmError::Invalid(reg::GET_STATE)), "{e}");
}

#[test]
fn error_and_warning_flags_stop_the_arm_except_on_recovery_requests() {
    for flag in [state_flag::ERROR, state_flag::WARNING] {
        let (cfg, seen) = scripted(Box::new(move |r| match r.register {
            reg::GET_ERROR => encode_response(r.transaction_id, r.register, flag, &[31, 9]),
            reg::GET_JOINT_POS => {
                encode_response(r.transaction_id, r.register, flag, &joints_data([0.0; 7]))
            }
            _ => encode_response(r.transaction_id, r.register, flag, &[4]),
        }));
        let mut arm = XArm::connect(cfg).expect("connect");
        // Recovery requests answer even with the flag up: reading the state and the codes, clearing
        // them, and stopping.
        assert_eq!(arm.get_state().expect("GET_STATE is a recovery request"), 4);
        assert_eq!(arm.error_warn().expect("GET_ERROR too"), (31, 9));
        arm.clean_error().expect("CLEAN_ERR too");
        arm.clean_warn().expect("CLEAN_WAR too");
        arm.set_state(ArmState::Stop).expect("SET_STATE stop too");
        // Anything else faults: the codes are read, a stop is sent, the error names the request.
        let e = arm
            .set_state(ArmState::Start)
            .expect_err("SET_STATE start is not recovery");
        assert!(
            matches!(&e, XArmError::Controller { error_code: 31, warn_code: 9, seen_on, stop_sent: true } if seen_on == "SET_STATE"),
            "{e}"
        );
        let e = arm.joint_positions().expect_err("flag up");
        assert!(
            matches!(&e, XArmError::Controller { seen_on, .. } if seen_on == "GET_JOINT_POS"),
            "{e}"
        );
        let regs: Vec<u8> = seen
            .lock()
            .expect("log")
            .iter()
            .map(|r| r.register)
            .collect();
        let n = regs.len();
        assert_eq!(
            regs[n - 3..],
            [reg::GET_JOINT_POS, reg::GET_ERROR, reg::SET_STATE],
            "after a fault: the codes, then stop"
        );
        let last = seen.lock().expect("log").last().map(|r| r.params.clone());
        assert_eq!(last, Some(vec![ArmState::Stop as u8]));
    }
}

#[test]
fn a_short_answer_is_short_data() {
    let (cfg, _) = scripted(Box::new(|r| {
        encode_response(r.transaction_id, r.register, 0, &[0; 4])
    }));
    let mut arm = XArm::connect(cfg).expect("connect");
    let e = arm.joint_positions().expect_err("4 of 28 bytes");
    assert!(
        matches!(
            e,
            XArmError::ShortData {
                register: reg::GET_JOINT_POS,
                expected: 28,
                got: 4
            }
        ),
        "{e}"
    );
}

/// A controller that accepts everything: joints at `q`, the TCP at `tcp_mm` (mm, as the controller
/// reports it), state 0.
fn accepting(q: [f32; 7], tcp_mm: [f32; 3]) -> (XArmConfig, Arc<Mutex<Vec<Request>>>) {
    scripted(Box::new(move |r| match r.register {
        reg::GET_JOINT_POS => encode_response(r.transaction_id, r.register, 0, &joints_data(q)),
        reg::GET_TCP_POSE => {
            let mut d = Vec::new();
            put_f32s(&mut d, &[tcp_mm[0], tcp_mm[1], tcp_mm[2], 0.0, 0.0, 0.0]);
            encode_response(r.transaction_id, r.register, 0, &d)
        }
        _ => encode_response(r.transaction_id, r.register, 0, &[4]),
    }))
}

fn f32s_of(params: &[u8]) -> Vec<f32> {
    params
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[test]
fn go_safe_sends_a_zero_velocity_then_the_controller_stop() {
    use fingereye_control::Arm;
    let (cfg, seen) = accepting([0.0; 7], [400.0, 0.0, 300.0]);
    let mut arm = XArm::connect(cfg).expect("connect");
    arm.go_safe().expect("safe");
    let log = seen.lock().expect("log");
    let regs: Vec<u8> = log.iter().map(|r| r.register).collect();
    assert_eq!(regs, [reg::VC_SET_CARTV, reg::SET_STATE]);
    assert_eq!(f32s_of(&log[0].params[..24]), [0.0; 6]);
    assert_eq!(log[1].params, [ArmState::Stop as u8]);
}

#[test]
fn limits_are_inclusive_at_their_bounds_and_refuse_beyond() {
    let (cfg, seen) = accepting([0.0; 7], [400.0, 0.0, 300.0]);
    let (lo, hi) = (cfg.joint_lower_rad.clone(), cfg.joint_upper_rad.clone());
    let (vmax, amax) = (cfg.max_joint_speed_rad_s, cfg.max_joint_acc_rad_s2);
    let mut arm = XArm::connect(cfg.clone()).expect("connect");
    let lower: [f64; 7] = lo.clone().try_into().expect("7");
    let upper: [f64; 7] = hi.clone().try_into().expect("7");
    arm.move_joints(&lower, vmax, amax)
        .expect("the lower limits and the maximum speed and acceleration are allowed");
    arm.move_joints(&upper, vmax, amax)
        .expect("the upper limits too");
    let sent = seen.lock().expect("log").len();
    for (target, speed, acc, what) in [
        (
            {
                let mut t = lower;
                t[2] = lo[2] - 1e-9;
                t
            },
            vmax,
            amax,
            "below a lower limit",
        ),
        (
            {
                let mut t = upper;
                t[6] = hi[6] + 1e-9;
                t
            },
            vmax,
            amax,
            "above an upper limit",
        ),
        (lower, 0.0, amax, "zero speed"),
        (lower, vmax * (1.0 + 1e-12), amax, "speed over the maximum"),
        (lower, vmax, 0.0, "zero acceleration"),
        (lower, vmax, -1.0, "negative acceleration"),
        (
            lower,
            vmax,
            amax * (1.0 + 1e-12),
            "acceleration over the maximum",
        ),
    ] {
        let e = arm.move_joints(&target, speed, acc).expect_err(what);
        assert!(matches!(e, XArmError::Limit(_)), "{what}: {e}");
    }
    assert_eq!(
        seen.lock().expect("log").len(),
        sent,
        "nothing refused was sent"
    );
    // A servo step of exactly the maximum is allowed; a hair more is not.
    let (cfg, _) = accepting([0.0; 7], [400.0, 0.0, 300.0]);
    let step = cfg.max_servo_step_rad;
    let mut arm = XArm::connect(cfg).expect("connect");
    arm.servo_joints(&[step, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        .expect("a full step");
    let e = arm
        .servo_joints(&[step, step * (2.0 + 1e-9), 0.0, 0.0, 0.0, 0.0, 0.0])
        .expect_err("over a step");
    assert!(matches!(e, XArmError::Limit(_)), "{e}");
}

#[test]
fn cartesian_velocity_is_sent_in_mm_per_s_and_kept_inside_the_workspace() {
    let base = XArmConfig {
        max_cartesian_speed_m_s: 0.25,
        velocity_duration_s: 0.5,
        ..XArmConfig::default()
    };
    // At exactly the speed limit: allowed, and sent in mm/s (linear) and rad/s (angular).
    let (cfg, seen) = accepting([0.0; 7], [400.0, 0.0, 300.0]);
    let cfg = XArmConfig {
        command_port: cfg.command_port,
        host: cfg.host,
        ..base.clone()
    };
    let vmax = cfg.max_cartesian_speed_m_s;
    let mut arm = XArm::connect(cfg).expect("connect");
    arm.cartesian_velocity([0.0, vmax, 0.0], [0.0, 0.0, 0.1])
        .expect("at the limit");
    let log = seen.lock().expect("log");
    let sent = log
        .iter()
        .find(|r| r.register == reg::VC_SET_CARTV)
        .expect("sent");
    assert_eq!(
        f32s_of(&sent.params[..24]),
        [0.0, (vmax * 1e3) as f32, 0.0, 0.0, 0.0, 0.1]
    );
    drop(log);
    // Near each upper face of the box (x 0.7, y 0.4, z 0.6 m), 0.5 s at +0.08 m/s stays inside,
    // at +0.2 m/s it would leave; moving back in is allowed.
    let max = base.workspace_max_m;
    for k in 0..3 {
        let mut tcp = [0.4f32, 0.0, 0.3];
        tcp[k] = (max[k] - 0.05) as f32;
        let tcp_mm = [tcp[0] * 1e3, tcp[1] * 1e3, tcp[2] * 1e3];
        for (speed, allowed) in [(0.08, true), (0.2, false), (-0.2, true)] {
            let (cfg, _) = accepting([0.0; 7], tcp_mm);
            let cfg = XArmConfig {
                command_port: cfg.command_port,
                host: cfg.host,
                ..base.clone()
            };
            let mut arm = XArm::connect(cfg).expect("connect");
            let mut v = [0.0; 3];
            v[k] = speed;
            let r = arm.cartesian_velocity(v, [0.0; 3]);
            assert_eq!(
                r.is_ok(),
                allowed,
                "axis {k}, {speed} m/s from {tcp:?}: {r:?}"
            );
        }
    }
}
