//! Property tests of the wire parsers on arbitrary byte streams: the Dynamixel Protocol 2.0
//! packet decoder and the emulated servos' instruction stream, the xArm command framing and its
//! report stream. None may panic on any input; where a parser claims to resynchronise (Dynamixel:
//! bytes before a header are skipped), a valid packet embedded in garbage is still found.
//!
//! Case counts are kept small (the whole file runs in well under a second in release).

use std::time::Duration;

use fingereye_hw::dxl::fake::{FakeBus, FakeServos, FAKE_MODEL_NUMBER};
use fingereye_hw::dxl::packet::{self, Instruction, HEADER};
use fingereye_hw::dxl::Dxl;
use fingereye_hw::xarm::protocol;
use fingereye_hw::xarm::report::{self, Report, ReportSplitter, COMMON_LEN, NORMAL_LEN};
use proptest::collection::vec;
use proptest::prelude::*;

/// Garbage that cannot form (or complete) a Protocol 2.0 header: no 0xFD byte.
fn headerless_garbage(max: usize) -> impl Strategy<Value = Vec<u8>> {
    vec(
        any::<u8>().prop_map(|b| if b == 0xFD { 0xFC } else { b }),
        0..max,
    )
}

/// Byte streams biased towards headers and plausible length fields.
fn header_rich(max: usize) -> impl Strategy<Value = Vec<u8>> {
    vec(
        prop_oneof![
            3 => vec(any::<u8>(), 0..8),
            1 => (any::<u8>(), any::<u16>()).prop_map(|(id, len)| {
                let mut v = HEADER.to_vec();
                v.push(id);
                v.extend_from_slice(&(len % 64).to_le_bytes());
                v
            }),
        ],
        0..max,
    )
    .prop_map(|chunks| chunks.concat())
}

/// Splits `data` at the given cut points (taken modulo its length).
fn split(data: &[u8], cuts: &[usize]) -> Vec<Vec<u8>> {
    let mut points: Vec<usize> = cuts.iter().map(|c| c % (data.len() + 1)).collect();
    points.sort_unstable();
    points.dedup();
    let mut out = Vec::new();
    let mut from = 0;
    for p in points.into_iter().chain([data.len()]) {
        out.push(data[from..p].to_vec());
        from = p;
    }
    out
}

fn statuses(mut out: &[u8]) -> Vec<packet::StatusPacket> {
    let mut found = Vec::new();
    while !out.is_empty() {
        match packet::decode_status(out) {
            Ok(Some((st, used))) => {
                found.push(st);
                out = &out[used..];
            }
            Ok(None) => break,
            Err(_) => out = &out[1..],
        }
    }
    found
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn dxl_decoders_never_panic(bytes in vec(any::<u8>(), 0..300), rich in header_rich(12)) {
        for b in [&bytes, &rich] {
            let _ = packet::decode(b);
            let _ = packet::decode_status(b);
        }
    }

    #[test]
    fn dxl_status_in_garbage_is_found(
        garbage in headerless_garbage(64),
        tail in vec(any::<u8>(), 0..16),
        id in 0u8..=252,
        error in any::<u8>(),
        params in vec(any::<u8>(), 0..40),
    ) {
        let pkt = packet::encode_status(id, error, &params);
        let mut buf = garbage.clone();
        buf.extend_from_slice(&pkt);
        buf.extend_from_slice(&tail);
        let found = packet::decode_status(&buf);
        prop_assert!(matches!(found, Ok(Some(_))), "{found:?}");
        if let Ok(Some((st, used))) = found {
            prop_assert_eq!(used, garbage.len() + pkt.len());
            prop_assert_eq!((st.id, st.error), (id, error));
            prop_assert_eq!(st.params, params);
        }
    }

    #[test]
    fn dxl_instruction_in_garbage_is_found(
        garbage in headerless_garbage(64),
        id in any::<u8>(),
        params in vec(prop_oneof![Just(0xFFu8), Just(0xFD), any::<u8>()], 0..40),
    ) {
        let pkt = packet::encode_instruction(id, Instruction::SyncWrite, &params);
        let mut buf = garbage.clone();
        buf.extend_from_slice(&pkt);
        let (raw, used) = packet::decode(&buf).ok().flatten().ok_or_else(|| {
            TestCaseError::fail("packet not found")
        })?;
        prop_assert_eq!(used, buf.len());
        prop_assert_eq!((raw.id, raw.instruction), (id, 0x83));
        prop_assert_eq!(raw.params, params);
    }

    /// The emulated servos read arbitrary garbage in arbitrary pieces, then still answer a ping
    /// (resynchronisation: skip to a header; drop bad packets; abandon a stalled one).
    #[test]
    fn fake_servos_resync_after_any_garbage(
        garbage in prop_oneof![vec(any::<u8>(), 0..200), header_rich(16)],
        cuts in vec(any::<usize>(), 0..6),
        id in 0u8..4,
    ) {
        let servos = FakeServos::new(&[0, 1, 2, 3]);
        let mut st = servos.state();
        for piece in split(&garbage, &cuts) {
            st.feed(&piece);
        }
        let _ = st.take_output();
        let ping = packet::encode_instruction(id, Instruction::Ping, &[]);
        for piece in split(&ping, &cuts) {
            st.feed(&piece);
        }
        let out = st.take_output();
        let answered = statuses(&out)
            .iter()
            .any(|s| s.id == id && s.params.get(..2) == Some(&FAKE_MODEL_NUMBER.to_le_bytes()[..]));
        prop_assert!(answered, "no ping answer from servo {}: {:02X?}", id, out);
    }

    /// Our client reads a status packet after arbitrary line noise without panicking, and
    /// succeeds when the noise holds no header.
    #[test]
    fn dxl_client_survives_line_noise(
        noise in prop_oneof![vec(any::<u8>(), 0..120), header_rich(8)],
        clean in headerless_garbage(60),
    ) {
        let bus = FakeBus::new(&[1]);
        let mut d = Dxl::new(bus.clone(), Duration::from_millis(1));
        bus.state().noise_next = noise;
        let _ = d.ping(1);
        bus.state().noise_next = clean;
        let r = d.read(1, 132, 4);
        prop_assert!(r.is_ok(), "{:?}", r);
    }

    #[test]
    fn xarm_frame_decoders_never_panic(bytes in vec(any::<u8>(), 0..300), len in any::<u16>()) {
        let _ = protocol::decode_request(&bytes);
        let _ = protocol::decode_response(&bytes);
        // The same bytes behind a valid private-protocol header with an arbitrary length.
        let mut framed = vec![0, 1, 0x00, 0x02];
        framed.extend_from_slice(&len.to_be_bytes());
        framed.extend_from_slice(&bytes);
        let _ = protocol::decode_request(&framed);
        let _ = protocol::decode_response(&framed);
        let _ = protocol::get_f32s(&bytes, bytes.len() / 3);
    }

    #[test]
    fn xarm_frames_round_trip_in_a_stream(
        frames in vec((any::<u16>(), any::<u8>(), any::<u8>(), vec(any::<u8>(), 0..64)), 1..5),
        tail in vec(any::<u8>(), 0..5),
    ) {
        let mut stream = Vec::new();
        for (tid, reg, state, data) in &frames {
            stream.extend(protocol::encode_response(*tid, *reg, *state, data));
        }
        // A partial header at the end is "not yet complete", not an error.
        stream.extend_from_slice(&tail);
        let mut rest = &stream[..];
        for (tid, reg, state, data) in &frames {
            let (r, used) = protocol::decode_response(rest).ok().flatten().ok_or_else(|| {
                TestCaseError::fail("frame not decoded")
            })?;
            prop_assert_eq!((r.transaction_id, r.register, r.state), (*tid, *reg, *state));
            prop_assert_eq!(&r.data, data);
            rest = &rest[used..];
        }
        let _ = protocol::decode_response(rest);
        let req = protocol::encode_request(7, protocol::reg::GET_JOINT_POS, &tail);
        let (r, used) = protocol::decode_request(&req).ok().flatten().ok_or_else(|| {
            TestCaseError::fail("request not decoded")
        })?;
        prop_assert_eq!((r.transaction_id, r.register, used), (7, 42, req.len()));
        prop_assert_eq!(r.params, tail);
    }

    #[test]
    fn xarm_report_parsers_never_panic(
        bytes in vec(any::<u8>(), 0..400),
        sized in vec(any::<u8>(), COMMON_LEN..260),
        cuts in vec(any::<usize>(), 0..8),
    ) {
        let _ = report::parse_report(&bytes);
        // A frame whose size field agrees with its length, arbitrary contents (NaNs included).
        let mut frame = sized.clone();
        let n = u32::try_from(frame.len()).unwrap_or(u32::MAX);
        frame[..4].copy_from_slice(&n.to_be_bytes());
        let _ = report::parse_report(&frame);
        let mut split_stream = ReportSplitter::default();
        for piece in split(&bytes, &cuts) {
            split_stream.push(&piece);
            while split_stream.next_report().is_some() {}
        }
    }

    #[test]
    fn xarm_reports_survive_any_chunking(
        joints in vec(-3.0f64..3.0, 7),
        cmd_num in any::<u16>(),
        count in 1usize..4,
        cuts in vec(any::<usize>(), 0..10),
    ) {
        let mut r = Report {
            size: NORMAL_LEN,
            state: 2,
            mode: 1,
            cmd_num,
            joints_rad: [0.0; 7],
            tcp_position_m: [0.3, -0.1, 0.25],
            tcp_rpy_rad: [3.1, 0.0, -1.5],
            torques_nm: [0.5; 7],
            error_code: Some(0),
            warn_code: Some(0),
        };
        for (k, q) in joints.iter().enumerate() {
            r.joints_rad[k] = *q;
        }
        let one = report::encode_report(NORMAL_LEN, &r);
        let stream: Vec<u8> = (0..count).flat_map(|_| one.clone()).collect();
        let mut s = ReportSplitter::default();
        let mut got = Vec::new();
        for piece in split(&stream, &cuts) {
            s.push(&piece);
            while let Some(rep) = s.next_report() {
                got.push(rep);
            }
        }
        prop_assert_eq!(got.len(), count);
        for rep in got {
            let rep = rep.map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(rep.cmd_num, cmd_num);
            for k in 0..7 {
                prop_assert!((rep.joints_rad[k] - joints[k]).abs() < 1e-6, "joint {}", k);
            }
        }
    }
}
