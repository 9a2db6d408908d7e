//! Protocol 2.0 packets: `FF FF FD 00 | id | length (u16 LE) | instruction | params | CRC (u16 LE)`.
//!
//! `length` counts the instruction, the (stuffed) parameters and the CRC. The CRC is the
//! Robotis CRC-16 (polynomial 0x8005, initial value 0, not reflected) over every byte from the
//! header up to the CRC. Byte stuffing: inside instruction + parameters, every `FF FF FD` is
//! followed by an extra `FD`, removed again on decode. A status packet has instruction 0x55 and an
//! error byte before its parameters (bit 7: hardware alert; bits 0–6: processing error number).

/// The packet header.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// The broadcast id (every servo executes; only sync/bulk reads answer).
pub const BROADCAST_ID: u8 = 0xFE;
/// Largest `length` field accepted on decode (a guard against waiting on a corrupt length).
pub const MAX_LENGTH: usize = 1024;

/// Protocol 2.0 instructions used here.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Instruction {
    /// 0x01
    Ping,
    /// 0x02
    Read,
    /// 0x03
    Write,
    /// 0x55: a status packet.
    Status,
    /// 0x82
    SyncRead,
    /// 0x83
    SyncWrite,
}

impl Instruction {
    /// The wire byte.
    pub fn byte(self) -> u8 {
        match self {
            Self::Ping => 0x01,
            Self::Read => 0x02,
            Self::Write => 0x03,
            Self::Status => 0x55,
            Self::SyncRead => 0x82,
            Self::SyncWrite => 0x83,
        }
    }

    /// The instruction for a wire byte, `None` for one not used here.
    pub fn from_byte(b: u8) -> Option<Self> {
        Some(match b {
            0x01 => Self::Ping,
            0x02 => Self::Read,
            0x03 => Self::Write,
            0x55 => Self::Status,
            0x82 => Self::SyncRead,
            0x83 => Self::SyncWrite,
            _ => return None,
        })
    }
}

/// Why bytes did not decode as a packet.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// The CRC did not match.
    #[error("CRC mismatch: packet says {got:#06x}, computed {computed:#06x}")]
    Crc {
        /// CRC in the packet.
        got: u16,
        /// CRC of the bytes.
        computed: u16,
    },
    /// The length field is impossible.
    #[error("length field {0} is out of range")]
    Length(usize),
    /// A status packet was expected.
    #[error("expected a status packet (0x55), got instruction {0:#04x}")]
    NotStatus(u8),
}

/// The Robotis CRC-16 (poly 0x8005, init 0, MSB first, no final xor).
pub fn crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0;
    for &b in data {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
        }
    }
    crc
}

fn stuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len() + 4);
    for &b in body {
        out.push(b);
        let n = out.len();
        if n >= 3 && out[n - 3..] == [0xFF, 0xFF, 0xFD] {
            out.push(0xFD);
        }
    }
    out
}

fn unstuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len());
    let mut i = 0;
    while i < body.len() {
        out.push(body[i]);
        if i >= 2 && body[i - 2..=i] == [0xFF, 0xFF, 0xFD] && body.get(i + 1) == Some(&0xFD) {
            i += 1; // skip the stuffing byte
        }
        i += 1;
    }
    out
}

/// Encodes a packet: header, id, length, then `first` (the instruction byte) and `params`
/// (stuffed), then the CRC.
pub fn encode(id: u8, first: u8, params: &[u8]) -> Vec<u8> {
    let mut body = Vec::with_capacity(params.len() + 1);
    body.push(first);
    body.extend_from_slice(params);
    let body = stuff(&body);
    let len = u16::try_from(body.len() + 2).unwrap_or(u16::MAX);
    let mut out = Vec::with_capacity(body.len() + 9);
    out.extend_from_slice(&HEADER);
    out.push(id);
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(&body);
    let crc = crc16(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

/// Encodes an instruction packet.
pub fn encode_instruction(id: u8, inst: Instruction, params: &[u8]) -> Vec<u8> {
    encode(id, inst.byte(), params)
}

/// Encodes a status packet (what a servo sends).
pub fn encode_status(id: u8, error: u8, params: &[u8]) -> Vec<u8> {
    let mut p = Vec::with_capacity(params.len() + 1);
    p.push(error);
    p.extend_from_slice(params);
    encode(id, Instruction::Status.byte(), &p)
}

/// A decoded packet: id, instruction byte, unstuffed parameters (for a status packet the error
/// byte is the first parameter).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawPacket {
    /// Servo id.
    pub id: u8,
    /// Instruction byte.
    pub instruction: u8,
    /// Parameters after unstuffing.
    pub params: Vec<u8>,
}

/// Decodes the first packet in `buf`. Leading bytes before a header are skipped. `Ok(None)`: no
/// complete packet yet; `Ok(Some((packet, consumed)))`; an error for a complete but invalid packet.
/// Never panics, whatever the bytes.
pub fn decode(buf: &[u8]) -> Result<Option<(RawPacket, usize)>, PacketError> {
    let Some(start) = buf.windows(4).position(|w| w == HEADER) else {
        return Ok(None);
    };
    let b = &buf[start..];
    if b.len() < 7 {
        return Ok(None);
    }
    let len = usize::from(u16::from_le_bytes([b[5], b[6]]));
    if !(3..=MAX_LENGTH).contains(&len) {
        return Err(PacketError::Length(len));
    }
    let total = 7 + len;
    if b.len() < total {
        return Ok(None);
    }
    let computed = crc16(&b[..total - 2]);
    let got = u16::from_le_bytes([b[total - 2], b[total - 1]]);
    if got != computed {
        return Err(PacketError::Crc { got, computed });
    }
    let body = unstuff(&b[7..total - 2]);
    let (instruction, params) = match body.split_first() {
        Some((i, p)) => (*i, p.to_vec()),
        None => return Err(PacketError::Length(len)),
    };
    Ok(Some((
        RawPacket {
            id: b[4],
            instruction,
            params,
        },
        start + total,
    )))
}

/// A decoded status packet.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StatusPacket {
    /// The servo.
    pub id: u8,
    /// The error byte.
    pub error: u8,
    /// Data after the error byte.
    pub params: Vec<u8>,
}

impl StatusPacket {
    /// Bit 7 of the error byte: the servo has a hardware error.
    pub fn hardware_alert(&self) -> bool {
        self.error & 0x80 != 0
    }
    /// Bits 0–6: the processing error number (0 = none).
    pub fn error_code(&self) -> u8 {
        self.error & 0x7F
    }
}

/// Decodes the first status packet in `buf` (see [`decode`]).
pub fn decode_status(buf: &[u8]) -> Result<Option<(StatusPacket, usize)>, PacketError> {
    match decode(buf)? {
        None => Ok(None),
        Some((raw, used)) => {
            if raw.instruction != Instruction::Status.byte() {
                return Err(PacketError::NotStatus(raw.instruction));
            }
            let Some((&error, params)) = raw.params.split_first() else {
                return Err(PacketError::Length(raw.params.len() + 3));
            };
            Ok(Some((
                StatusPacket {
                    id: raw.id,
                    error,
                    params: params.to_vec(),
                },
                used,
            )))
        }
    }
}

/// Human-readable text of a processing error number.
pub fn describe_error(code: u8) -> &'static str {
    match code {
        1 => "result fail (1)",
        2 => "instruction error (2)",
        3 => "CRC error (3)",
        4 => "data range error (4)",
        5 => "data length error (5)",
        6 => "data limit error (6)",
        7 => "access error (7)",
        _ => "unknown processing error",
    }
}

/// Names of the set bits of the X-series Hardware Error Status register (address 70).
pub fn describe_hardware_error(bits: u8) -> String {
    const NAMES: [(u8, &str); 5] = [
        (0, "input voltage"),
        (2, "overheating"),
        (3, "motor encoder"),
        (4, "electrical shock"),
        (5, "overload"),
    ];
    let names: Vec<&str> = NAMES
        .iter()
        .filter(|(bit, _)| bits & (1 << bit) != 0)
        .map(|(_, n)| *n)
        .collect();
    if names.is_empty() {
        format!("hardware error status {bits:#04x}")
    } else {
        format!("{} ({bits:#04x})", names.join(", "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|h| u8::from_str_radix(h, 16).unwrap_or(0))
            .collect()
    }

    #[test]
    fn robotis_example_packets_crc() {
        // Ping id 1, its status (model 0x0406, firmware 0x26), read 4 bytes at 132 of id 1 and its
        // status, write 512 to goal position (116) of id 1, sync write ids 1 and 2 at 116.
        assert_eq!(
            encode_instruction(1, Instruction::Ping, &[]),
            hex("FF FF FD 00 01 03 00 01 19 4E")
        );
        assert_eq!(
            encode_status(1, 0, &[0x06, 0x04, 0x26]),
            hex("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")
        );
        assert_eq!(
            encode_instruction(1, Instruction::Read, &[0x84, 0x00, 0x04, 0x00]),
            hex("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15")
        );
        assert_eq!(
            encode_status(1, 0, &[0xA6, 0, 0, 0]),
            hex("FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0")
        );
        assert_eq!(
            encode_instruction(1, Instruction::Write, &[0x74, 0x00, 0x00, 0x02, 0x00, 0x00]),
            hex("FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89")
        );
        assert_eq!(
            encode_instruction(
                BROADCAST_ID,
                Instruction::SyncWrite,
                &hex("74 00 04 00 01 96 00 00 00 02 AA 00 00 00")
            ),
            hex("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87")
        );
    }

    #[test]
    fn encode_decode_round_trip_with_stuffing() {
        let params = [0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF, 0xFD];
        let pkt = encode_instruction(3, Instruction::Write, &params);
        // Two stuffing bytes were added.
        assert_eq!(pkt.len(), 10 + params.len() + 2);
        let (raw, used) = decode(&pkt).ok().flatten().expect("complete packet");
        assert_eq!(used, pkt.len());
        assert_eq!(raw.id, 3);
        assert_eq!(raw.instruction, 0x03);
        assert_eq!(raw.params, params);
    }

    #[test]
    fn bad_crc_short_and_garbage() {
        let mut pkt = encode_status(1, 0, &[1, 2, 3]);
        assert_eq!(decode(&pkt[..pkt.len() - 1]), Ok(None));
        let n = pkt.len();
        pkt[n - 1] ^= 0x55;
        assert!(matches!(decode(&pkt), Err(PacketError::Crc { .. })));
        let mut g = vec![0x00, 0x13, 0xFF];
        g.extend(encode_status(2, 0x80, &[]));
        let (st, used) = decode_status(&g).ok().flatten().expect("status");
        assert_eq!((st.id, st.hardware_alert(), used), (2, true, g.len()));
        assert!(matches!(
            decode(&[0xFF, 0xFF, 0xFD, 0x00, 1, 0xFF, 0xFF]),
            Err(PacketError::Length(_))
        ));
    }

    #[test]
    fn every_instruction_byte_maps_back_and_unknown_ones_do_not() {
        for inst in [
            Instruction::Ping,
            Instruction::Read,
            Instruction::Write,
            Instruction::Status,
            Instruction::SyncRead,
            Instruction::SyncWrite,
        ] {
            assert_eq!(Instruction::from_byte(inst.byte()), Some(inst));
        }
        assert_eq!(Instruction::from_byte(0x55), Some(Instruction::Status));
        for b in [0x00, 0x04, 0x08, 0x54, 0x56, 0x84, 0xFF] {
            assert_eq!(Instruction::from_byte(b), None, "{b:#04x}");
        }
    }

    #[test]
    fn error_byte_bits_and_texts() {
        // Bit 7 is the hardware alert, bits 0-6 the processing error (Protocol 2.0 status packet).
        let st = |error| StatusPacket {
            id: 1,
            error,
            params: vec![],
        };
        assert!(
            !st(0x00).hardware_alert() && !st(0x01).hardware_alert() && !st(0x7F).hardware_alert()
        );
        assert!(st(0x80).hardware_alert() && st(0x87).hardware_alert());
        assert_eq!((st(0x87).error_code(), st(0x80).error_code()), (7, 0));
        let texts: Vec<&str> = (1..=7).map(describe_error).collect();
        for (k, t) in (1..=7).zip(&texts) {
            assert!(t.ends_with(&format!("({k})")), "{t}");
        }
        assert_eq!(texts[2], "CRC error (3)");
        assert_eq!(texts[6], "access error (7)");
        assert_eq!(describe_error(0), "unknown processing error");
        assert_eq!(describe_error(8), "unknown processing error");
    }

    #[test]
    fn a_status_without_its_error_byte_is_a_length_error() {
        // Length field 3: the instruction byte and the CRC, no error byte.
        let pkt = encode(1, Instruction::Status.byte(), &[]);
        assert_eq!(decode_status(&pkt), Err(PacketError::Length(3)));
    }

    #[test]
    fn only_a_stuffing_byte_after_the_header_pattern_is_dropped() {
        // FF FF FD inside a body is followed by the stuffing byte FD, which unstuffing drops; any other
        // byte after the pattern (no encoder writes that) is kept as it is.
        assert_eq!(
            unstuff(&[1, 0xFF, 0xFF, 0xFD, 0xFD, 2]),
            [1, 0xFF, 0xFF, 0xFD, 2]
        );
        assert_eq!(unstuff(&[0xFF, 0xFF, 0xFD, 0x07]), [0xFF, 0xFF, 0xFD, 0x07]);
        assert_eq!(
            unstuff(&stuff(&[0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD])),
            [0xFF, 0xFF, 0xFD, 0xFF, 0xFF, 0xFD]
        );
    }

    #[test]
    fn fuzz_decode_never_panics() {
        // A deterministic xorshift stream of random buffers, some seeded with a header.
        let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s
        };
        for _ in 0..20_000 {
            let len = (next() % 40) as usize;
            let mut buf: Vec<u8> = (0..len).map(|_| next() as u8).collect();
            if next() % 2 == 0 {
                let at = (next() as usize) % (buf.len() + 1);
                buf.splice(at..at, HEADER);
            }
            let _ = decode(&buf);
            let _ = decode_status(&buf);
        }
    }
}
