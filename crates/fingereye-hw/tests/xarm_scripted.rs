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
