//! The Dynamixel fake on a pseudo-terminal, driven through real serial clients: the `dynamixel2`
//! crate's (what the rig uses) and ours ([`SerialBus`] + [`Dxl`]), each opening the pty slave
//! like a serial port at 4 Mbaud.

use std::f64::consts::PI;
use std::time::Duration;

use fingereye_hw::dxl::fake::{addr, FakeServos, FAKE_MODEL_NUMBER};
use fingereye_hw::dxl::leap::{
    FailureAction, FailurePolicy, LeapConfig, LeapError, LeapHand, URDF_LIMITS,
};
use fingereye_hw::dxl::packet::{self, Instruction};
use fingereye_hw::dxl::pty::PtyFakeBus;
use fingereye_hw::dxl::{Bus, Dxl, DxlError, Dynamixel2Client, SerialBus, ServoLink};

const BAUD: u32 = 4_000_000;

fn leap_fake() -> PtyFakeBus {
    PtyFakeBus::leap().expect("pty fake")
}

fn cfg(fake: &PtyFakeBus) -> LeapConfig {
    LeapConfig {
        port: fake.port_name(),
        timeout_ms: 20,
        ..LeapConfig::default()
    }
}

fn d2(fake: &PtyFakeBus) -> Dynamixel2Client {
    Dynamixel2Client::open(fake.path(), BAUD).expect("dynamixel2 opens the pty slave at 4 Mbaud")
}

fn hand_d2(fake: &PtyFakeBus, cfg: LeapConfig) -> LeapHand<Dynamixel2Client> {
    let mut h = LeapHand::new(d2(fake), cfg).expect("valid config");
    h.initialize().expect("initialize over dynamixel2");
    h
}

/// Waits until the fake has executed everything sent so far: a write-only transaction (sync
/// write, broadcast) returns once its bytes are in the pty, and the answer to a ping comes after
/// the fake has read them.
fn barrier(h: &mut LeapHand<Dynamixel2Client>, id: u8) {
    h.dxl_mut().ping(id).expect("barrier ping");
}

fn u16_at(fake: &PtyFakeBus, id: u8, a: usize) -> u16 {
    let st = fake.state();
    let t = &st.servos[usize::from(id)].table;
    u16::from_le_bytes([t[a], t[a + 1]])
}

fn i32_at(fake: &PtyFakeBus, id: u8, a: usize) -> i32 {
    let st = fake.state();
    let t = &st.servos[usize::from(id)].table;
    i32::from_le_bytes([t[a], t[a + 1], t[a + 2], t[a + 3]])
}

#[test]
fn both_clients_open_the_pty_at_4_mbaud() {
    let fake = leap_fake();
    assert!(
        fake.port_name().starts_with("/dev/pts/"),
        "{:?}",
        fake.path()
    );
    let c = d2(&fake);
    assert_eq!(c.baud_rate(), BAUD);
    drop(c);
    SerialBus::open(&fake.port_name(), BAUD).expect("serial2 opens the pty slave at 4 Mbaud");
}

#[test]
fn the_real_rig_entry_points_open_the_pty() {
    let fake = leap_fake();
    let mut h = LeapHand::open(cfg(&fake)).expect("LeapHand::open (dynamixel2) on the pty");
    assert_eq!(h.dxl_mut().baud_rate(), BAUD);
    h.command(&[0.3; 16]).expect("command");
    assert!((h.read_state().expect("read").positions[0] - 0.3).abs() <= PI / 4096.0);
    drop(h);
    let mut h = LeapHand::open_serial(cfg(&fake)).expect("LeapHand::open_serial on the pty");
    assert!((h.read_state().expect("read").positions[0] - 0.3).abs() <= PI / 4096.0);
    let e = LeapHand::open(LeapConfig {
        port: "/dev/does-not-exist-dxl".into(),
        ..cfg(&fake)
    })
    .expect_err("no such port");
    assert!(
        matches!(e, LeapError::Open { ref port, .. } if port == "/dev/does-not-exist-dxl"),
        "{e}"
    );
    assert!(e.to_string().contains("/dev/does-not-exist-dxl"), "{e}");
}

#[test]
fn dynamixel2_pings_all_16_ids_and_reads_and_writes() {
    let fake = leap_fake();
    let mut c = d2(&fake);
    for id in 0..16u8 {
        let (model, firmware) = c.ping(id).unwrap_or_else(|e| panic!("ping {id}: {e}"));
        assert_eq!((model, firmware), (FAKE_MODEL_NUMBER, 0x2E), "servo {id}");
    }
    assert!(
        matches!(c.ping(20), Err(DxlError::Timeout { id: 20, .. })),
        "no servo 20"
    );
    assert!(!c.write_u16(3, 84, 321).expect("write P gain"));
    assert_eq!(u16_at(&fake, 3, 84), 321);
    let r = c.read(3, 84, 2).expect("read P gain");
    assert_eq!(
        (r.id, r.data, r.hardware_alert),
        (3, vec![0x41, 0x01], false)
    );
    // Operating mode with torque on: the servo's access error, through dynamixel2's error type.
    c.write_u8(3, 64, 1).expect("torque on");
    assert!(matches!(
        c.write_u8(3, 11, 5),
        Err(DxlError::Servo { id: 3, code: 7 })
    ));
    let received = fake.state().received.clone();
    assert_eq!(received.iter().filter(|&&i| i == 0x01).count(), 17, "pings");
}

#[test]
fn leap_hand_over_dynamixel2_initialises_reads_and_writes_clamped_goals() {
    let fake = leap_fake();
    let mut h = hand_d2(&fake, cfg(&fake));
    for id in 0..16u8 {
        let st = fake.state();
        let t = &st.servos[usize::from(id)].table;
        assert_eq!(t[addr::OPERATING_MODE], 5, "servo {id} mode");
        assert_eq!(t[addr::TORQUE_ENABLE], 1, "servo {id} torque");
    }
    assert_eq!(u16_at(&fake, 0, 84), 450, "side-to-side kP × 0.75");
    assert_eq!(u16_at(&fake, 1, 84), 600);
    assert_eq!(u16_at(&fake, 8, 80), 150);
    assert_eq!(u16_at(&fake, 2, 82), 0);
    assert_eq!(u16_at(&fake, 15, 102), 700, "current limit, mA");
    // The fake's motors start at 2048 ticks, which is joint zero through the π offset.
    let st = h.read_state().expect("read");
    assert!(st.positions.iter().all(|q| q.abs() < 1e-12), "{st:?}");

    let mut q: Vec<f64> = (0..16).map(|j| 0.05 * f64::from(j % 4)).collect();
    q[1] = 3.0; // above 2.23
    q[14] = -2.0; // below −1.20
    assert_eq!(h.command(&q).expect("command"), 2, "two joints clamped");
    barrier(&mut h, 0);
    let c = h.config().clone();
    assert_eq!(
        i32_at(&fake, 1, addr::GOAL_POSITION),
        c.to_ticks(URDF_LIMITS[1].1)
    );
    assert_eq!(
        i32_at(&fake, 14, addr::GOAL_POSITION),
        c.to_ticks(URDF_LIMITS[14].0)
    );
    // Joint 0.15 rad (servo 3) → round((0.15 + π) · 4096 / 2π) = 2146 ticks.
    assert_eq!(i32_at(&fake, 3, addr::GOAL_POSITION), 2146);
    let st = h.read_state().expect("read");
    for j in 0..16 {
        let want = q[j].clamp(URDF_LIMITS[j].0, URDF_LIMITS[j].1);
        assert!(
            (st.positions[j] - want).abs() <= PI / 4096.0 + 1e-12,
            "joint {j}: {} vs {want}",
            st.positions[j]
        );
    }
    // A servo moved by hand to motor 270° reads joint +π/2.
    h.set_torque(false).expect("torque off");
    barrier(&mut h, 0);
    fake.state().set_present_ticks(3, 3072);
    let st = h.read_state().expect("read");
    assert!((st.positions[3] - PI / 2.0).abs() < 1e-12);
}

#[test]
fn servo_that_stops_answering_mid_run_holds_or_goes_limp() {
    let fake = leap_fake();
    let mut h = hand_d2(&fake, cfg(&fake));
    h.command(&[0.1; 16]).expect("command");
    h.read_state().expect("read before the fault");
    fake.state().silent.insert(9);
    let e = h.read_state().expect_err("servo 9 is silent");
    match &e {
        LeapError::Comm {
            attempts,
            last,
            action,
            ..
        } => {
            assert_eq!((*attempts, *action), (3, FailureAction::Held));
            assert!(matches!(last, DxlError::Timeout { id: 9, .. }), "{last}");
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(e.to_string().contains("servo 9"), "{e}");
    assert!(
        fake.state()
            .servos
            .iter()
            .all(|s| s.table[addr::TORQUE_ENABLE] == 1),
        "holding: torque stays on"
    );

    let fake = leap_fake();
    let mut h = hand_d2(
        &fake,
        LeapConfig {
            on_comm_failure: FailurePolicy::Limp,
            ..cfg(&fake)
        },
    );
    h.read_state().expect("read before the fault");
    fake.state().silent.insert(4);
    let e = h.read_state().expect_err("servo 4 is silent");
    assert!(
        matches!(
            e,
            LeapError::Comm {
                action: FailureAction::WentLimp,
                last: DxlError::Timeout { id: 4, .. },
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("servo 4"), "{e}");
    barrier(&mut h, 0);
    let st = fake.state();
    for s in st.servos.iter().filter(|s| s.id != 4) {
        assert_eq!(s.table[addr::TORQUE_ENABLE], 0, "servo {} limp", s.id);
    }
}

#[test]
fn hardware_error_bit_and_corrupt_crc_over_dynamixel2() {
    let fake = leap_fake();
    let mut h = hand_d2(&fake, cfg(&fake));
    fake.state().corrupt_next = 1;
    h.read_state().expect("retried after a CRC error");
    assert_eq!(h.retries_used(), 1);
    fake.state().inject_hardware_error(7, 0x20);
    let e = h.read_state().expect_err("hardware error");
    assert!(
        matches!(e, LeapError::Hardware(ref f) if f == &[(7, 0x20)]),
        "{e}"
    );
    assert!(e.to_string().contains("servo 7: overload"), "{e}");
    fake.state().inject_hardware_error(7, 0);
    h.read_state().expect("cleared");
}

#[test]
fn both_clients_skip_line_noise_before_a_status_packet() {
    let fake = leap_fake();
    let mut c = d2(&fake);
    fake.state().noise_next = vec![0x00, 0xFF, 0x13, 0xFF, 0xFF, 0x77];
    assert_eq!(
        c.ping(5).expect("dynamixel2 after noise").0,
        FAKE_MODEL_NUMBER
    );
    drop(c);
    let bus = SerialBus::open(&fake.port_name(), BAUD).expect("open");
    let mut d = Dxl::new(bus, Duration::from_millis(50));
    fake.state().noise_next = vec![0xAA; 9];
    assert_eq!(d.ping(6).expect("ours after noise").0, FAKE_MODEL_NUMBER);
}

#[test]
fn dynamixel2_wrapper_refuses_unequal_sync_write_blocks() {
    let fake = leap_fake();
    let mut c = d2(&fake);
    let e = c
        .sync_write(116, &[(1, vec![0; 4]), (2, vec![0; 2])])
        .expect_err("unequal blocks");
    assert!(matches!(e, DxlError::Protocol { id: 2, .. }), "{e}");
    let rs = c.sync_read(&[0, 1, 2], 132, 4).expect("sync read");
    assert_eq!(
        rs.iter().map(|r| r.id).collect::<Vec<_>>(),
        vec![0, 1, 2],
        "answers in id order"
    );
}

#[test]
fn our_client_drives_the_hand_on_the_pty_too() {
    let fake = leap_fake();
    let bus = SerialBus::open(&fake.port_name(), BAUD).expect("open");
    let mut h = LeapHand::new(bus, cfg(&fake)).expect("config");
    h.initialize().expect("initialize over SerialBus");
    h.command(&[0.2; 16]).expect("command");
    let st = h.read_state().expect("read");
    assert!((st.positions[5] - 0.2).abs() <= PI / 4096.0, "{st:?}");
    fake.state().silent.insert(2);
    let e = h.read_state().expect_err("servo 2 is silent");
    assert!(
        matches!(
            e,
            LeapError::Comm {
                last: DxlError::Timeout { id: 2, .. },
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn pty_fake_resynchronises_on_garbage() {
    let fake = PtyFakeBus::start(FakeServos::new(&[1, 2])).expect("pty fake");
    let bus = SerialBus::open(&fake.port_name(), BAUD).expect("open");
    let mut d = Dxl::new(bus, Duration::from_millis(50));
    // Garbage, a bad-CRC packet, and a header whose length (64) waits for bytes that never come.
    let mut junk = vec![0x00, 0x13, 0xFF, 0xFF, 0x42];
    let mut bad = packet::encode_instruction(1, Instruction::Ping, &[]);
    let n = bad.len();
    bad[n - 1] ^= 0x5A;
    junk.extend(bad);
    junk.extend([0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x40, 0x00]);
    d.bus_mut().write_all(&junk).expect("write junk");
    std::thread::sleep(Duration::from_millis(20));
    let (model, _) = d.ping(2).expect("ping after garbage");
    assert_eq!(model, FAKE_MODEL_NUMBER);
    assert!(
        fake.state().rejected >= 2,
        "rejected {}",
        fake.state().rejected
    );
    // Garbage again between two transactions.
    d.bus_mut().write_all(&[0xAA; 7]).expect("garbage");
    assert_eq!(d.ping(1).expect("ping").0, FAKE_MODEL_NUMBER);
}
