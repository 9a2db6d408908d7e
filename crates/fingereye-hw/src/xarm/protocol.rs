//! Command-port framing (TCP 502), private protocol:
//!
//! request  = `transaction_id u16 BE | protocol_id u16 BE | length u16 BE | register u8 | params`
//! with `length = 1 + params.len()`;
//! response = the same header, `register u8`, `state u8`, then `length − 2` data bytes.
//!
//! protocol_id is 0x0002 (private). Floats are fp32 little-endian; u16 fields big-endian. The
//! response state byte: 0x10 not ready, 0x08 invalid command, 0x40 an error code is present,
//! 0x20 a warning code is present (read them with [`reg::GET_ERROR`]).

/// The private protocol id.
pub const PROTOCOL_PRIVATE: u16 = 0x0002;
/// Largest length field accepted (a guard against corrupt frames).
pub const MAX_LENGTH: usize = 4096;

/// State-byte flags of a response.
pub mod state_flag {
    /// The controller is not ready.
    pub const NOT_READY: u8 = 0x10;
    /// The command was invalid.
    pub const INVALID: u8 = 0x08;
    /// An error code is present.
    pub const ERROR: u8 = 0x40;
    /// A warning code is present.
    pub const WARNING: u8 = 0x20;
}

/// Registers (function codes) used here, from the UFACTORY SDK.
pub mod reg {
    /// Enable/disable motion: `[axis (8 = all), enable]`.
    pub const MOTION_EN: u8 = 11;
    /// Set state: `[0 start | 3 pause | 4 stop]`.
    pub const SET_STATE: u8 = 12;
    /// Get state: answers 1 byte.
    pub const GET_STATE: u8 = 13;
    /// Get error and warning codes: answers `[error, warn]`.
    pub const GET_ERROR: u8 = 15;
    /// Clear the error.
    pub const CLEAN_ERR: u8 = 16;
    /// Clear the warning.
    pub const CLEAN_WAR: u8 = 17;
    /// Set mode: `[mode]`.
    pub const SET_MODE: u8 = 19;
    /// Joint move: 7 joints (rad), speed (rad/s), acc (rad/s²), time: 10 × fp32.
    pub const MOVE_JOINT: u8 = 23;
    /// Joint servo target (mode 1): 7 joints (rad), velocity, acc, time: 10 × fp32.
    pub const MOVE_SERVOJ: u8 = 29;
    /// TCP pose: answers 6 × fp32 (mm, rad).
    pub const GET_TCP_POSE: u8 = 41;
    /// Joint positions: answers 7 × fp32 (rad).
    pub const GET_JOINT_POS: u8 = 42;
    /// Cartesian velocity (mode 5): 6 × fp32 (mm/s, rad/s), coord byte, duration fp32 (s).
    pub const VC_SET_CARTV: u8 = 82;
}

/// Why bytes did not decode as a frame.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The length field is impossible.
    #[error("frame length field {0} is out of range")]
    Length(usize),
    /// The protocol id is not the private one.
    #[error("protocol id {0:#06x} is not the private protocol (0x0002)")]
    Protocol(u16),
}

/// A decoded request (what the controller receives).
#[derive(Clone, Debug, PartialEq)]
pub struct Request {
    /// Transaction id.
    pub transaction_id: u16,
    /// Register.
    pub register: u8,
    /// Parameters.
    pub params: Vec<u8>,
}

/// A decoded response.
#[derive(Clone, Debug, PartialEq)]
pub struct Response {
    /// Transaction id (echoes the request's).
    pub transaction_id: u16,
    /// Register (echoes the request's).
    pub register: u8,
    /// State byte (see [`state_flag`]).
    pub state: u8,
    /// Data after the state byte.
    pub data: Vec<u8>,
}

/// Encodes a request.
pub fn encode_request(transaction_id: u16, register: u8, params: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(7 + params.len());
    out.extend_from_slice(&transaction_id.to_be_bytes());
    out.extend_from_slice(&PROTOCOL_PRIVATE.to_be_bytes());
    out.extend_from_slice(
        &u16::try_from(1 + params.len())
            .unwrap_or(u16::MAX)
            .to_be_bytes(),
    );
    out.push(register);
    out.extend_from_slice(params);
    out
}

/// Encodes a response.
pub fn encode_response(transaction_id: u16, register: u8, state: u8, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(8 + data.len());
    out.extend_from_slice(&transaction_id.to_be_bytes());
    out.extend_from_slice(&PROTOCOL_PRIVATE.to_be_bytes());
    out.extend_from_slice(
        &u16::try_from(2 + data.len())
            .unwrap_or(u16::MAX)
            .to_be_bytes(),
    );
    out.push(register);
    out.push(state);
    out.extend_from_slice(data);
    out
}

fn header(buf: &[u8], min_len: usize) -> Result<Option<(u16, usize)>, FrameError> {
    if buf.len() < 6 {
        return Ok(None);
    }
    let tid = u16::from_be_bytes([buf[0], buf[1]]);
    let prot = u16::from_be_bytes([buf[2], buf[3]]);
    if prot != PROTOCOL_PRIVATE {
        return Err(FrameError::Protocol(prot));
    }
    let len = usize::from(u16::from_be_bytes([buf[4], buf[5]]));
    if !(min_len..=MAX_LENGTH).contains(&len) {
        return Err(FrameError::Length(len));
    }
    if buf.len() < 6 + len {
        return Ok(None);
    }
    Ok(Some((tid, len)))
}

/// Decodes the first request in `buf`: `Ok(None)` while incomplete. Never panics.
pub fn decode_request(buf: &[u8]) -> Result<Option<(Request, usize)>, FrameError> {
    let Some((transaction_id, len)) = header(buf, 1)? else {
        return Ok(None);
    };
    Ok(Some((
        Request {
            transaction_id,
            register: buf[6],
            params: buf[7..6 + len].to_vec(),
        },
        6 + len,
    )))
}

/// Decodes the first response in `buf`: `Ok(None)` while incomplete. Never panics.
pub fn decode_response(buf: &[u8]) -> Result<Option<(Response, usize)>, FrameError> {
    let Some((transaction_id, len)) = header(buf, 2)? else {
        return Ok(None);
    };
    Ok(Some((
        Response {
            transaction_id,
            register: buf[6],
            state: buf[7],
            data: buf[8..6 + len].to_vec(),
        },
        6 + len,
    )))
}

/// Appends fp32 LE values.
pub fn put_f32s(out: &mut Vec<u8>, values: &[f32]) {
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
}

/// Reads `n` fp32 LE values from the start of `data`; `None` when it is too short.
pub fn get_f32s(data: &[u8], n: usize) -> Option<Vec<f32>> {
    if data.len() < 4 * n {
        return None;
    }
    Some(
        data.chunks_exact(4)
            .take(n)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn framing_facts() {
        // SET_STATE 0 with transaction 1: 00 01 | 00 02 | 00 02 | 0C | 00.
        assert_eq!(
            encode_request(1, reg::SET_STATE, &[0]),
            vec![0, 1, 0, 2, 0, 2, 12, 0]
        );
        // A response with two data bytes has length 4 (register + state + 2).
        let r = encode_response(7, reg::GET_ERROR, 0x40, &[22, 0]);
        assert_eq!(&r[..8], &[0, 7, 0, 2, 0, 4, 15, 0x40]);
        let (d, used) = decode_response(&r).ok().flatten().expect("complete");
        assert_eq!(
            (d.transaction_id, d.register, d.state, d.data, used),
            (7, 15, 0x40, vec![22, 0], 10)
        );
        // Floats little-endian: 1.0f32 = 00 00 80 3F.
        let mut v = Vec::new();
        put_f32s(&mut v, &[1.0]);
        assert_eq!(v, vec![0, 0, 0x80, 0x3F]);
    }

    #[test]
    fn short_and_malformed_frames_are_errors_not_panics() {
        let r = encode_response(1, 42, 0, &[0; 28]);
        for cut in 0..r.len() {
            assert_eq!(decode_response(&r[..cut]), Ok(None));
        }
        assert_eq!(
            decode_response(&[0, 1, 0, 0, 0, 2, 1, 0]),
            Err(FrameError::Protocol(0))
        );
        assert_eq!(
            decode_response(&[0, 1, 0, 2, 0, 1, 1]),
            Err(FrameError::Length(1))
        );
        assert_eq!(
            decode_request(&[0, 1, 0, 2, 0, 0]),
            Err(FrameError::Length(0))
        );
        assert!(get_f32s(&[0; 27], 7).is_none());
    }

    #[test]
    fn fuzz_decoders_never_panic() {
        let mut s: u64 = 0x2545_F491_4F6C_DD1D;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        for _ in 0..20_000 {
            let len = (next() % 24) as usize;
            let mut buf: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            if buf.len() >= 4 && next() % 2 == 0 {
                buf[2] = 0;
                buf[3] = 2;
            }
            let _ = decode_request(&buf);
            let _ = decode_response(&buf);
        }
    }
}
