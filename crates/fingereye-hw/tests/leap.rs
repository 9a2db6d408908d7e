//! The LEAP Hand driver and the Protocol 2.0 client against the emulated bus.

use std::f64::consts::PI;
use std::time::Duration;

use fingereye_control::Hand;
use fingereye_hw::dxl::fake::{addr, FakeBus};
use fingereye_hw::dxl::leap::{
    FailureAction, FailurePolicy, LeapConfig, LeapError, LeapHand, URDF_LIMITS,
};
use fingereye_hw::dxl::packet::{self, Instruction, PacketError};
use fingereye_hw::dxl::{Bus, Dxl, DxlError};

fn cfg() -> LeapConfig {
    LeapConfig {
        timeout_ms: 2,
        ..LeapConfig::default()
    }
}

fn hand(cfg: LeapConfig) -> (FakeBus, LeapHand<FakeBus>) {
    let bus = FakeBus::leap();
    let mut h = LeapHand::new(bus.clone(), cfg).expect("valid config");
    h.initialize().expect("initialize");
    (bus, h)
}

fn u16_at(bus: &FakeBus, id: u8, a: usize) -> u16 {
    let st = bus.state();
    let s = st.servos.iter().find(|s| s.id == id).expect("servo");
    u16::from_le_bytes([s.table[a], s.table[a + 1]])
}

fn i32_at(bus: &FakeBus, id: u8, a: usize) -> i32 {
    let st = bus.state();
    let s = st.servos.iter().find(|s| s.id == id).expect("servo");
    i32::from_le_bytes([s.table[a], s.table[a + 1], s.table[a + 2], s.table[a + 3]])
}

#[test]
fn initialize_writes_mode_gains_limits_and_torque() {
    let (bus, _h) = hand(cfg());
    for id in 0..16u8 {
        let st = bus.state();
        let s = &st.servos[usize::from(id)];
        assert_eq!(s.table[addr::OPERATING_MODE], 5, "servo {id} mode");
        assert_eq!(s.table[addr::TORQUE_ENABLE], 1, "servo {id} torque");
    }
    assert_eq!(u16_at(&bus, 0, 84), 450, "side-to-side kP × 0.75");
    assert_eq!(u16_at(&bus, 1, 84), 600);
    assert_eq!(u16_at(&bus, 4, 80), 150);
    assert_eq!(u16_at(&bus, 5, 80), 200);
    assert_eq!(u16_at(&bus, 9, 82), 0);
    assert_eq!(
        u16_at(&bus, 15, 102),
        700,
        "current limit (goal current), mA"
    );
}

#[test]
fn command_and_read_round_trip_with_pi_offset() {
    let (bus, mut h) = hand(cfg());
    let q: Vec<f64> = (0..16).map(|j| 0.1 * (j as f64 % 5.0) - 0.1).collect();
    h.command_positions(&q).expect("command");
    // Motor zero is joint −π: joint 0 → 2048 ticks.
    assert_eq!(i32_at(&bus, 1, addr::GOAL_POSITION), 2048);
    // Joint 0.2 rad (servo 3) → round((0.2 + π) · 4096 / 2π) = 2178 ticks.
    assert_eq!(i32_at(&bus, 3, addr::GOAL_POSITION), 2178);
    let mut out = vec![0.0; 16];
    h.read_positions(&mut out).expect("read");
    for j in 0..16 {
        assert!(
            (out[j] - q[j]).abs() <= PI / 4096.0 + 1e-12,
            "joint {j}: {} vs {}",
            out[j],
            q[j]
        );
    }
    // A servo moved by hand to motor 270° reads joint +π/2.
    h.set_torque(false).expect("torque off");
    bus.state().set_present_ticks(3, 3072);
    let st = h.read_state().expect("state");
    assert!((st.positions[3] - PI / 2.0).abs() < 1e-12);
    assert_eq!(st.velocities.len(), 16);
    assert_eq!(h.joint_count(), 16);
}

#[test]
fn commands_are_clamped_to_joint_limits_and_nan_refused() {
    let (bus, mut h) = hand(cfg());
    let mut q = vec![0.0; 16];
    q[1] = 3.0; // above 2.23
    q[14] = -2.0; // below −1.20
    assert_eq!(h.command(&q).expect("clamped"), 2);
    let c = h.config().clone();
    assert_eq!(
        i32_at(&bus, 1, addr::GOAL_POSITION),
        c.to_ticks(URDF_LIMITS[1].1)
    );
    assert_eq!(
        i32_at(&bus, 14, addr::GOAL_POSITION),
        c.to_ticks(URDF_LIMITS[14].0)
    );
    q[2] = f64::NAN;
    assert!(matches!(h.command(&q), Err(LeapError::BadCommand(ref m)) if m.contains("joint 2")));
    assert!(matches!(
        h.command(&[0.0; 3]),
        Err(LeapError::BadCommand(_))
    ));
}

#[test]
fn transient_timeouts_and_crc_errors_are_retried() {
    let (bus, mut h) = hand(cfg());
    bus.state().drop_next = 1;
    h.read_state().expect("retried after a dropped answer");
    assert_eq!(h.retries_used(), 1);
    bus.state().corrupt_next = 1;
    h.read_state().expect("retried after a CRC error");
    assert_eq!(h.retries_used(), 2);
}

#[test]
fn spent_budget_holds_or_goes_limp() {
    let (bus, mut h) = hand(cfg());
    bus.state().silent.insert(5);
    match h.read_state() {
        Err(LeapError::Comm {
            attempts,
            last,
            action,
            ..
        }) => {
            assert_eq!((attempts, action), (3, FailureAction::Held));
            assert!(matches!(last, DxlError::Timeout { id: 5, .. }), "{last}");
        }
        other => panic!("unexpected {other:?}"),
    }
    assert_eq!(
        bus.state().servos[0].table[addr::TORQUE_ENABLE],
        1,
        "holding: torque stays on"
    );

    let (bus, mut h) = hand(LeapConfig {
        on_comm_failure: FailurePolicy::Limp,
        ..cfg()
    });
    bus.state().corrupt_next = 1000;
    let e = h.read_state().expect_err("every answer corrupt");
    match &e {
        LeapError::Comm { last, action, .. } => {
            assert_eq!(*action, FailureAction::WentLimp);
            assert!(
                matches!(
                    last,
                    DxlError::Packet {
                        source: PacketError::Crc { .. },
                        ..
                    }
                ),
                "{last}"
            );
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(e.to_string().contains("CRC"), "{e}");
    let st = bus.state();
    assert!(
        st.servos.iter().all(|s| s.table[addr::TORQUE_ENABLE] == 0),
        "limp: torque off everywhere"
    );
}

#[test]
fn hardware_errors_are_read_and_reported() {
    let (bus, mut h) = hand(cfg());
    bus.state().inject_hardware_error(7, 0x20);
    let e = h.read_state().expect_err("hardware error");
    assert!(
        matches!(e, LeapError::Hardware(ref f) if f == &[(7, 0x20)]),
        "{e}"
    );
    assert!(e.to_string().contains("servo 7: overload"), "{e}");
    assert_eq!(h.hardware_errors().expect("read"), vec![(7, 0x20)]);
    bus.state().inject_hardware_error(7, 0);
    h.read_state().expect("cleared");
}

#[test]
fn protocol_client_over_the_fake_bus() {
    let bus = FakeBus::new(&[1, 2]);
    let mut d = Dxl::new(bus.clone(), Duration::from_millis(2));
    assert_eq!(
        d.ping(1).expect("ping").0,
        fingereye_hw::dxl::fake::FAKE_MODEL_NUMBER
    );
    d.write(1, 116, &1000i32.to_le_bytes()).expect("write");
    d.write(1, 64, &[1]).expect("torque");
    let r = d.read(1, 132, 4).expect("read");
    assert_eq!(
        i32::from_le_bytes([r.data[0], r.data[1], r.data[2], r.data[3]]),
        1000
    );
    d.sync_write(
        116,
        &[
            (1, 1500i32.to_le_bytes().to_vec()),
            (2, 2500i32.to_le_bytes().to_vec()),
        ],
    )
    .expect("sync write");
    let rs = d.sync_read(&[1, 2], 116, 4).expect("sync read");
    assert_eq!(
        rs.iter()
            .map(|r| (r.id, r.data.clone()))
            .collect::<Vec<_>>(),
        vec![
            (1, 1500i32.to_le_bytes().to_vec()),
            (2, 2500i32.to_le_bytes().to_vec())
        ]
    );
    // Operating mode with torque on: access error from the servo.
    assert!(matches!(
        d.write(1, 11, &[5]),
        Err(DxlError::Servo { id: 1, code: 7 })
    ));
    // Out-of-table read: data range error.
    assert!(matches!(
        d.read(2, 250, 10),
        Err(DxlError::Servo { id: 2, code: 4 })
    ));
    // Missing servo: timeout.
    assert!(matches!(d.ping(9), Err(DxlError::Timeout { id: 9, .. })));
    // The sync read went out as one broadcast packet with the id list.
    assert_eq!(
        packet::encode_instruction(0xFE, Instruction::SyncRead, &[0x74, 0, 4, 0, 1, 2])[..8],
        [0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x09, 0x00, 0x82]
    );
}

#[test]
fn fake_bus_survives_garbage() {
    let mut bus = FakeBus::leap();
    let mut s: u64 = 0x1234_5678_9ABC_DEF1;
    for _ in 0..3000 {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        let mut bytes: Vec<u8> = s.to_le_bytes().to_vec();
        if s.is_multiple_of(3) {
            bytes.splice(0..0, packet::HEADER);
        }
        bus.write_all(&bytes).expect("write");
    }
    bus.clear_input().expect("clear");
    // Still answers.
    let mut d = Dxl::new(bus, Duration::from_millis(2));
    d.bus_mut()
        .write_all(&[0xFF, 0xFF, 0xFD, 0x00, 0x00, 0x40, 0x00])
        .expect("stuck header");
    let _ = d.ping(0);
}

#[test]
fn config_toml_is_validated_with_field_names() {
    let c = LeapConfig::default();
    let text = toml::to_string(&c).expect("serialise");
    assert_eq!(LeapConfig::from_toml(&text).expect("parse"), c);
    let e = LeapConfig::from_toml("kp = [1, 2, 3]").expect_err("short kp");
    assert_eq!(e.field, "kp");
    let e = LeapConfig::from_toml("baud_rate = 12345").expect_err("baud");
    assert_eq!(e.field, "baud_rate");
    let e = LeapConfig::from_toml("on_comm_failure = \"explode\"").expect_err("policy");
    assert_eq!(e.field, "(toml)");
    let c = LeapConfig::from_toml("on_comm_failure = \"limp\"\nretries = 5").expect("parse");
    assert_eq!((c.on_comm_failure, c.retries), (FailurePolicy::Limp, 5));
}

#[test]
fn a_control_loop_can_tell_a_timeout_from_a_protocol_error_from_a_safety_stop() {
    // Through the hardware-neutral `Hand` trait, as the control loops see the driver.
    use fingereye_control::DeviceError;
    let mut q = vec![0.0; 16];

    let (bus, mut h) = hand(cfg());
    bus.state().silent.insert(5);
    let e = Hand::read_positions(&mut h, &mut q).expect_err("servo 5 is silent");
    assert!(matches!(e, DeviceError::Timeout(_)), "{e:?}");
    assert!(e.is_timeout() && !e.is_safety_stop());
    assert!(
        matches!(
            e.cause().downcast_ref::<LeapError>(),
            Some(LeapError::Comm {
                last: DxlError::Timeout { id: 5, .. },
                ..
            })
        ),
        "the driver's error is the cause: {e:?}"
    );

    let (bus, mut h) = hand(cfg());
    bus.state().corrupt_next = 1000;
    let e = Hand::read_positions(&mut h, &mut q).expect_err("every answer corrupt");
    assert!(matches!(e, DeviceError::Protocol(_)), "{e:?}");

    let (bus, mut h) = hand(cfg());
    bus.state().inject_hardware_error(7, 0x20);
    let e = Hand::read_positions(&mut h, &mut q).expect_err("overloaded servo");
    assert!(e.is_safety_stop(), "{e:?}");
    assert!(e.to_string().contains("servo 7: overload"), "{e}");

    let (_bus, mut h) = hand(cfg());
    let e = Hand::read_positions(&mut h, &mut [0.0; 3]).expect_err("3 slots for 16 joints");
    assert!(matches!(e, DeviceError::BadRequest(_)), "{e:?}");
}
