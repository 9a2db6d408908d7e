//! Leader–follower teleoperation over ZeroMQ on loopback: our leader serving fake devices, our
//! follower client, and raw REQ sockets speaking the authors' exact strings.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use fingereye_hw::dxl::fake::FakeBus;
use fingereye_hw::dxl::leap::{LeapConfig, LeapHand};
use fingereye_hw::teleop::{
    LeaderClient, LeaderDevices, LeaderServer, Request, TeleopConfig, TeleopError,
};
use fingereye_hw::xarm::fake::FakeXArm;
use fingereye_hw::xarm::report::NORMAL_LEN;
use fingereye_hw::xarm::XArm;

/// A passive leader hand (torque off) on the emulated bus, its joints set to `q`.
fn leader_hand(q: &[f64; 16]) -> (FakeBus, LeapHand<FakeBus>) {
    let bus = FakeBus::leap();
    let cfg = LeapConfig {
        timeout_ms: 5,
        ..LeapConfig::default()
    };
    let mut hand = LeapHand::new(bus.clone(), cfg.clone()).expect("config");
    hand.set_torque(false).expect("torque off");
    for (id, &qi) in q.iter().enumerate() {
        let ticks = cfg.to_ticks(qi);
        bus.state()
            .set_present_ticks(u8::try_from(id).expect("id"), ticks);
    }
    (bus, hand)
}

fn test_cfg() -> TeleopConfig {
    TeleopConfig {
        endpoint: "tcp://127.0.0.1:*".into(),
        timeout_ms: 500,
        ..TeleopConfig::default()
    }
}

/// Runs a leader in a thread; returns its endpoint, the stop flag and the join handle.
fn spawn_leader(
    cfg: TeleopConfig,
    devices: LeaderDevices,
) -> (
    zmq::Context,
    String,
    Arc<AtomicBool>,
    std::thread::JoinHandle<Result<fingereye_hw::teleop::LeaderStats, TeleopError>>,
) {
    let ctx = zmq::Context::new();
    let mut server = LeaderServer::bind(&ctx, cfg, devices).expect("bind");
    let endpoint = server.endpoint().to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let handle = std::thread::spawn(move || server.run(&flag));
    (ctx, endpoint, stop, handle)
}

fn pose() -> [f64; 16] {
    let mut q = [0.0; 16];
    q[1] = 0.7;
    q[2] = -0.1;
    q[5] = 0.4;
    q[12] = 1.2;
    q[14] = -0.5;
    q
}

#[test]
fn follower_reads_the_passive_leader_hand_with_locked_joints() {
    let q = pose();
    let (_bus, hand) = leader_hand(&q);
    let mut cfg = test_cfg();
    // Coin standing locks middle and ring (joints 4–11) at the follower's init values.
    cfg.locked_joints = (4..12).collect();
    cfg.locked_values_rad = vec![0.0; 8];
    let devices = LeaderDevices {
        hand: Box::new(hand),
        arm: None,
        on_init: None,
    };
    let (ctx, endpoint, stop, handle) = spawn_leader(cfg.clone(), devices);
    let mut client =
        LeaderClient::connect(&ctx, TeleopConfig { endpoint, ..cfg }).expect("connect");
    let got = client.leap_angles().expect("angles");
    let tick = 2.0 * std::f64::consts::PI / 4096.0;
    for j in 0..16 {
        let want = if (4..12).contains(&j) { 0.0 } else { q[j] };
        assert!(
            (got[j] - want).abs() <= tick,
            "joint {j}: {} vs {want}",
            got[j]
        );
    }
    assert_eq!(client.request(Request::Init).ok(), Some(None));
    // No arm on this leader: get_all_joint_values is answered with an error status, not a hang.
    let err = client.all_angles();
    assert!(
        matches!(err, Err(TeleopError::Leader(ref m)) if m.contains("no arm")),
        "{err:?}"
    );
    stop.store(true, Ordering::Relaxed);
    let stats = handle.join().expect("thread").expect("server");
    assert_eq!(stats.answered, 2);
    assert_eq!(stats.device_errors, 1);
}

#[test]
fn leader_with_arm_serves_all_joints_to_an_authors_style_client() {
    let q = pose();
    let (_bus, hand) = leader_hand(&q);
    let fake_arm = FakeXArm::start(NORMAL_LEN, Duration::from_millis(5)).expect("fake arm");
    let arm_q = [0.1, -0.2, 0.3, 0.5, -0.1, 0.2, 0.0];
    fake_arm.state().joints = arm_q;
    let arm = XArm::connect(fake_arm.config()).expect("connect");
    let devices = LeaderDevices {
        hand: Box::new(hand),
        arm: Some(Box::new(arm)),
        on_init: None,
    };
    let (ctx, endpoint, stop, handle) = spawn_leader(test_cfg(), devices);

    // What the authors' follower does: a REQ socket, a JSON string, a JSON reply.
    let req = ctx.socket(zmq::REQ).expect("socket");
    req.set_rcvtimeo(2000).expect("timeout");
    req.connect(&endpoint).expect("connect");
    req.send(r#"{"command": "get_all_joint_values"}"#, 0)
        .expect("send");
    let reply = req.recv_string(0).expect("reply").expect("utf-8");
    let v: serde_json::Value = serde_json::from_str(&reply).expect("json");
    let angles: Vec<f64> = v["angles"]
        .as_array()
        .expect("angles")
        .iter()
        .filter_map(serde_json::Value::as_f64)
        .collect();
    assert_eq!(angles.len(), 23);
    for j in 0..7 {
        // The wire carries f32.
        assert!((angles[j] - arm_q[j]).abs() < 1e-6, "arm {j}");
    }
    assert!((angles[7 + 12] - q[12]).abs() < 2e-3);

    // Garbage gets an error status back and the server keeps serving.
    req.send(&b"\x00\xffnot json"[..], 0).expect("send");
    let reply = req.recv_string(0).expect("reply").expect("utf-8");
    assert!(reply.contains("\"status\":\"error\""), "{reply}");
    req.send(r#"{"command": "get_leap_joint_values"}"#, 0)
        .expect("send");
    let reply = req.recv_string(0).expect("reply").expect("utf-8");
    assert!(reply.contains("angles"), "{reply}");

    stop.store(true, Ordering::Relaxed);
    let stats = handle.join().expect("thread").expect("server");
    assert_eq!(stats.refused, 1);
    assert_eq!(stats.answered, 2);
}

#[test]
fn follower_times_out_cleanly_and_reconnects_when_the_leader_appears() {
    // Reserve a port by binding and closing a leader, so the client has a real address to wait on.
    let ctx = zmq::Context::new();
    let probe = ctx.socket(zmq::REP).expect("socket");
    probe.bind("tcp://127.0.0.1:*").expect("bind");
    let endpoint = probe.get_last_endpoint().expect("endpoint").expect("utf-8");
    drop(probe);

    let cfg = TeleopConfig {
        endpoint: endpoint.clone(),
        timeout_ms: 150,
        ..TeleopConfig::default()
    };
    let mut client = LeaderClient::connect(&ctx, cfg.clone()).expect("connect");
    let err = client.leap_angles();
    // The request gave up at the configured timeout (the error says which), nothing longer.
    assert!(
        matches!(&err, Err(TeleopError::Timeout { timeout_ms: 150, endpoint }) if *endpoint == cfg.endpoint),
        "{err:?}"
    );
    assert_eq!(client.timeouts(), 1);

    // The leader comes up on that address; the same client recovers without being rebuilt.
    let q = pose();
    let (_bus, hand) = leader_hand(&q);
    let devices = LeaderDevices {
        hand: Box::new(hand),
        arm: None,
        on_init: None,
    };
    let mut server = LeaderServer::bind(&ctx, cfg, devices).expect("bind again");
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let handle = std::thread::spawn(move || server.run(&flag));
    let mut got = None;
    for _ in 0..20 {
        if let Ok(a) = client.leap_angles() {
            got = Some(a);
            break;
        }
    }
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("thread").expect("server");
    let got = got.expect("the client reconnected");
    assert!((got[1] - q[1]).abs() < 2e-3);
}

#[test]
fn follower_refuses_replies_outside_the_joint_limits() {
    // A rogue leader: answers every request with a hand angle of 3 rad on joint 1.
    let ctx = zmq::Context::new();
    let rep = ctx.socket(zmq::REP).expect("socket");
    rep.bind("tcp://127.0.0.1:*").expect("bind");
    let endpoint = rep.get_last_endpoint().expect("ep").expect("utf-8");
    let handle = std::thread::spawn(move || {
        rep.set_rcvtimeo(3000).expect("timeout");
        if rep.recv_bytes(0).is_ok() {
            let mut q = vec![0.0; 16];
            q[1] = 3.0;
            let msg = serde_json::json!({ "angles": q }).to_string();
            rep.send(msg.as_bytes(), 0).expect("send");
        }
    });
    let mut client = LeaderClient::connect(
        &ctx,
        TeleopConfig {
            endpoint,
            ..TeleopConfig::default()
        },
    )
    .expect("connect");
    let err = client.leap_angles();
    handle.join().expect("thread");
    match err {
        Err(TeleopError::Invalid { reason, .. }) => {
            assert!(reason.contains("LEAP joint 1"), "{reason}")
        }
        other => panic!("expected an invalid reply, got {other:?}"),
    }
}
