//! The controller's report streams. Each frame is `data_size u32 BE` (the whole frame's length,
//! these 4 bytes included), `state_mode u8` (low nibble state, high nibble mode), `cmd_num u16 BE`,
//! then fp32 LE: 7 joint angles (rad), the TCP pose (x, y, z mm; roll, pitch, yaw rad), 7 joint
//! torques: 87 bytes, the whole "real" frame (port 30003) of a controller without a force-torque
//! sensor; with one, the real frame goes on with the sensor's external and raw force (6 × fp32 each)
//! at 87..135 and still has no codes. The normal (30001, 145 bytes; 133 on older firmware) and rich
//! (30002, 587 bytes; 233 on older firmware) frames go on with `mtbrake u8, mtable u8, error_code u8,
//! warn_code u8` at 87..91, the TCP offset (6 × fp32) at 91..115, the TCP load (4 × fp32) at 115..131,
//! the collision/teach sensitivities at 131..133 and the gravity direction at 133..145; only the
//! codes of that tail are parsed. Layouts as the vendor's Python SDK reads them (`xarm/x3/report.py`),
//! pinned byte for byte in `tests/xarm_vendor_frames.rs`.

use std::io::Read;

/// Report ports.
pub mod port {
    /// Normal report (145-byte frames; 133 on older firmware).
    pub const NORMAL: u16 = 30001;
    /// Rich report (587-byte frames; 233 on older firmware).
    pub const RICH: u16 = 30002;
    /// "Real" report (87-byte frames, 135 with a force-torque sensor).
    pub const REAL: u16 = 30003;
}

/// Length of the common prefix (= the "real" frame).
pub const COMMON_LEN: usize = 87;
/// Length of a "real" frame from a controller with a force-torque sensor (no codes either).
pub const REAL_FT_LEN: usize = 135;
/// Length of a normal frame (current firmware).
pub const NORMAL_LEN: usize = 145;
/// Length of a rich frame (current firmware).
pub const RICH_LEN: usize = 587;
/// End of the error and warning codes in normal and rich frames.
const CODES_END: usize = 91;

/// Whether a frame of `len` bytes carries the error and warning codes at 89..91: normal and rich
/// frames do; real-port frames (87 bytes, or 135 with the force-torque data at 87..135) do not.
fn has_codes(len: usize) -> bool {
    len >= CODES_END && len != REAL_FT_LEN
}
/// Largest frame accepted.
pub const MAX_FRAME: usize = 4096;

/// Why a report frame was rejected.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ReportError {
    /// The frame is shorter than the 87-byte common part.
    #[error("report frame of {0} bytes is shorter than the 87-byte common part")]
    Short(usize),
    /// The size field disagrees with the frame or is out of range.
    #[error("report size field {0} is out of range or disagrees with the frame")]
    Size(usize),
    /// A value is not finite.
    #[error("report field {0} is not finite")]
    NonFinite(&'static str),
}

/// One parsed report frame, SI units.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Frame length.
    pub size: usize,
    /// Controller state (low nibble).
    pub state: u8,
    /// Controller mode (high nibble).
    pub mode: u8,
    /// Commands queued in the controller.
    pub cmd_num: u16,
    /// Joint angles, rad.
    pub joints_rad: [f64; 7],
    /// TCP position, m.
    pub tcp_position_m: [f64; 3],
    /// TCP orientation (roll, pitch, yaw), rad.
    pub tcp_rpy_rad: [f64; 3],
    /// Joint torques, N·m.
    pub torques_nm: [f64; 7],
    /// Error code (normal/rich frames only; `None` on the real port).
    pub error_code: Option<u8>,
    /// Warning code (normal/rich frames only; `None` on the real port).
    pub warn_code: Option<u8>,
}

fn f32_at(b: &[u8], i: usize) -> f64 {
    f64::from(f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]))
}

/// Parses one whole frame. Never panics.
pub fn parse_report(frame: &[u8]) -> Result<Report, ReportError> {
    if frame.len() < COMMON_LEN {
        return Err(ReportError::Short(frame.len()));
    }
    let size = u32::from_be_bytes([frame[0], frame[1], frame[2], frame[3]]) as usize;
    if size != frame.len() {
        return Err(ReportError::Size(size));
    }
    let mut joints_rad = [0.0; 7];
    let mut torques_nm = [0.0; 7];
    for j in 0..7 {
        joints_rad[j] = f32_at(frame, 7 + 4 * j);
        torques_nm[j] = f32_at(frame, 59 + 4 * j);
    }
    let mut tcp_position_m = [0.0; 3];
    let mut tcp_rpy_rad = [0.0; 3];
    for k in 0..3 {
        tcp_position_m[k] = f32_at(frame, 35 + 4 * k) * 1e-3;
        tcp_rpy_rad[k] = f32_at(frame, 47 + 4 * k);
    }
    if joints_rad.iter().any(|v| !v.is_finite()) {
        return Err(ReportError::NonFinite("joint angles"));
    }
    if tcp_position_m
        .iter()
        .chain(&tcp_rpy_rad)
        .any(|v| !v.is_finite())
    {
        return Err(ReportError::NonFinite("tcp pose"));
    }
    let (error_code, warn_code) = if has_codes(frame.len()) {
        (Some(frame[89]), Some(frame[90]))
    } else {
        (None, None)
    };
    Ok(Report {
        size,
        state: frame[4] & 0x0F,
        mode: frame[4] >> 4,
        cmd_num: u16::from_be_bytes([frame[5], frame[6]]),
        joints_rad,
        tcp_position_m,
        tcp_rpy_rad,
        torques_nm,
        error_code,
        warn_code,
    })
}

/// Encodes a frame of `len` bytes (87 or 135 real, 145 normal, 587 rich; zero beyond the fields set
/// here), as the controller does; used by the fake.
pub fn encode_report(len: usize, r: &Report) -> Vec<u8> {
    let len = len.max(COMMON_LEN);
    let mut b = vec![0u8; len];
    b[..4].copy_from_slice(&u32::try_from(len).unwrap_or(u32::MAX).to_be_bytes());
    b[4] = (r.state & 0x0F) | (r.mode << 4);
    b[5..7].copy_from_slice(&r.cmd_num.to_be_bytes());
    let mut put = |i: usize, v: f64| b[i..i + 4].copy_from_slice(&(v as f32).to_le_bytes());
    for j in 0..7 {
        put(7 + 4 * j, r.joints_rad[j]);
        put(59 + 4 * j, r.torques_nm[j]);
    }
    for k in 0..3 {
        put(35 + 4 * k, r.tcp_position_m[k] * 1e3);
        put(47 + 4 * k, r.tcp_rpy_rad[k]);
    }
    if has_codes(len) {
        b[89] = r.error_code.unwrap_or(0);
        b[90] = r.warn_code.unwrap_or(0);
    }
    b
}

/// Splits a byte stream into frames by their size field.
#[derive(Debug, Default)]
pub struct ReportSplitter {
    buf: Vec<u8>,
}

impl ReportSplitter {
    /// Appends received bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next complete frame, parsed; `None` while incomplete. A bad size field is an error and
    /// clears the buffer (the stream cannot be resynchronised; reconnect).
    pub fn next_report(&mut self) -> Option<Result<Report, ReportError>> {
        if self.buf.len() < 4 {
            return None;
        }
        let size =
            u32::from_be_bytes([self.buf[0], self.buf[1], self.buf[2], self.buf[3]]) as usize;
        if !(COMMON_LEN..=MAX_FRAME).contains(&size) {
            self.buf.clear();
            return Some(Err(ReportError::Size(size)));
        }
        if self.buf.len() < size {
            return None;
        }
        let frame: Vec<u8> = self.buf.drain(..size).collect();
        Some(parse_report(&frame))
    }
}

/// A blocking reader of one report stream.
#[derive(Debug)]
pub struct ReportReader<R: Read> {
    src: R,
    split: ReportSplitter,
}

impl<R: Read> ReportReader<R> {
    /// Reads from `src` (a connected `TcpStream`).
    pub fn new(src: R) -> Self {
        Self {
            src,
            split: ReportSplitter::default(),
        }
    }

    /// Blocks for the next frame; an I/O error (timeout, closed stream) or a bad frame is an error.
    pub fn next_report(&mut self) -> Result<Report, crate::xarm::XArmError> {
        let mut buf = [0u8; 512];
        loop {
            if let Some(r) = self.split.next_report() {
                return r.map_err(crate::xarm::XArmError::Report);
            }
            // EINTR from a signal during the read (sockets with a timeout are not restarted).
            let n = match self.src.read(&mut buf) {
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                r => r.map_err(|e| crate::xarm::XArmError::Io {
                    context: "reading the report stream",
                    source: e,
                })?,
            };
            if n == 0 {
                return Err(crate::xarm::XArmError::Disconnected("report stream closed"));
            }
            self.split.push(&buf[..n]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Report {
        Report {
            size: 0,
            state: 2,
            mode: 5,
            cmd_num: 3,
            joints_rad: [0.1, -0.2, 0.3, 1.0, 0.0, 0.5, -1.5],
            tcp_position_m: [0.3, -0.05, 0.25],
            tcp_rpy_rad: [3.1, 0.0, -0.2],
            torques_nm: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
            error_code: Some(0),
            warn_code: Some(0),
        }
    }

    #[test]
    fn report_layouts_round_trip() {
        for (len, codes) in [
            (COMMON_LEN, false),
            (REAL_FT_LEN, false),
            (133, true),
            (NORMAL_LEN, true),
            (233, true),
            (RICH_LEN, true),
        ] {
            let mut s = sample();
            s.error_code = Some(22);
            s.warn_code = Some(11);
            let b = encode_report(len, &s);
            assert_eq!(b.len(), len);
            let r = parse_report(&b).expect("valid frame");
            assert_eq!((r.state, r.mode, r.cmd_num, r.size), (2, 5, 3, len));
            assert!((r.joints_rad[6] + 1.5).abs() < 1e-6);
            assert!((r.tcp_position_m[2] - 0.25).abs() < 1e-6);
            assert_eq!(r.error_code, if codes { Some(22) } else { None });
            assert_eq!(r.warn_code, if codes { Some(11) } else { None });
        }
        // Byte facts: size BE, state/mode nibbles.
        let b = encode_report(COMMON_LEN, &sample());
        assert_eq!(&b[..5], &[0, 0, 0, 87, 0x52]);
    }

    #[test]
    fn a_frame_that_arrives_exactly_whole_is_parsed_at_once() {
        // The controller sends one frame per period: with nothing after it in the buffer it must
        // still come out, not wait for the next period's bytes.
        let b = encode_report(NORMAL_LEN, &sample());
        let mut sp = ReportSplitter::default();
        sp.push(&b[..b.len() - 1]);
        assert!(sp.next_report().is_none());
        sp.push(&b[b.len() - 1..]);
        assert!(matches!(sp.next_report(), Some(Ok(_))));
        assert!(sp.next_report().is_none());
        // A bad size field is reported as soon as its 4 bytes are in.
        let mut sp = ReportSplitter::default();
        sp.push(&[0, 0, 0]);
        assert!(sp.next_report().is_none());
        sp.push(&[7]);
        assert!(matches!(sp.next_report(), Some(Err(ReportError::Size(7)))));
    }

    /// Hands out its bytes in two halves with an EINTR between them, then a real error.
    struct Interrupted {
        halves: Vec<Vec<u8>>,
        calls: usize,
    }

    impl Read for Interrupted {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            self.calls += 1;
            if self.calls == 2 {
                return Err(std::io::ErrorKind::Interrupted.into());
            }
            match self.halves.pop() {
                Some(h) => {
                    buf[..h.len()].copy_from_slice(&h);
                    Ok(h.len())
                }
                None => Err(std::io::ErrorKind::ConnectionReset.into()),
            }
        }
    }

    #[test]
    fn a_signal_during_a_read_is_not_a_stream_error() {
        let b = encode_report(NORMAL_LEN, &sample());
        let (first, second) = b.split_at(b.len() / 2);
        let mut reader = ReportReader::new(Interrupted {
            halves: vec![second.to_vec(), first.to_vec()],
            calls: 0,
        });
        assert!(
            reader.next_report().is_ok(),
            "EINTR mid-frame lost the frame"
        );
        assert!(matches!(
            reader.next_report(),
            Err(crate::xarm::XArmError::Io { .. })
        ));
    }

    #[test]
    fn splitter_handles_fragments_and_bad_sizes() {
        let b = encode_report(NORMAL_LEN, &sample());
        let mut sp = ReportSplitter::default();
        let mut stream = b.clone();
        stream.extend(&b);
        for chunk in stream.chunks(10) {
            sp.push(chunk);
        }
        assert!(matches!(sp.next_report(), Some(Ok(_))));
        assert!(matches!(sp.next_report(), Some(Ok(_))));
        assert!(sp.next_report().is_none());
        sp.push(&[0, 0, 0, 5, 1, 2, 3]);
        assert_eq!(sp.next_report(), Some(Err(ReportError::Size(5))));
        assert_eq!(parse_report(&b[..50]), Err(ReportError::Short(50)));
        let mut wrong = b.clone();
        wrong[3] = 200;
        assert_eq!(parse_report(&wrong), Err(ReportError::Size(200)));
    }

    #[test]
    fn fuzz_parser_never_panics() {
        let mut s: u64 = 0xDEAD_BEEF_1234_5678;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        let mut sp = ReportSplitter::default();
        for _ in 0..5_000 {
            let len = (next() % 300) as usize;
            let mut buf: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            if len >= 4 && next() % 2 == 0 {
                buf[..4].copy_from_slice(&(len as u32).to_be_bytes());
            }
            let _ = parse_report(&buf);
            sp.push(&buf);
            while let Some(_r) = sp.next_report() {}
        }
    }
}
