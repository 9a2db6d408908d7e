//! An emulated Dynamixel chain, in two layers:
//!
//! - the servo model, [`FakeServos`] (shared [`FakeState`]): X-series servos (a 256-byte control
//!   table each) that parse Protocol 2.0 instruction packets fed to them byte by byte
//!   ([`FakeState::feed`], resynchronising on garbage) and queue their status packets
//!   ([`FakeState::take_output`]), with injectable faults: silent servos, dropped or
//!   CRC-corrupted answers, line noise before an answer, hardware errors;
//! - its transports: [`FakeBus`], an in-process [`Bus`], and [`super::pty::PtyFakeBus`], which
//!   answers on a pseudo-terminal that any serial client (our [`super::SerialBus`], `dynamixel2`)
//!   opens like a real port.
//!
//! Emulated behaviour: ping, read, write, sync read, sync write, broadcast write; writing the
//! operating mode (11) with torque on answers an access error as a real servo does; with torque on,
//! the present position (132) follows the goal position (116) at once; a hardware error sets
//! register 70, turns torque off (the servo's shutdown) and sets the alert bit in every status.

use std::collections::{HashSet, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use super::packet::{self, Instruction, BROADCAST_ID};
use super::Bus;

/// Model number the fake answers a ping with (an arbitrary stand-in, not a real model's).
pub const FAKE_MODEL_NUMBER: u16 = 0x04B0;
/// Control-table addresses the fake gives meaning to.
pub mod addr {
    /// Operating mode (1 byte).
    pub const OPERATING_MODE: usize = 11;
    /// Torque enable (1 byte).
    pub const TORQUE_ENABLE: usize = 64;
    /// Hardware error status (1 byte).
    pub const HARDWARE_ERROR: usize = 70;
    /// Goal position (4 bytes).
    pub const GOAL_POSITION: usize = 116;
    /// Present current (2 bytes).
    pub const PRESENT_CURRENT: usize = 126;
    /// Present position (4 bytes).
    pub const PRESENT_POSITION: usize = 132;
}

/// One emulated servo.
#[derive(Clone, Debug)]
pub struct FakeServo {
    /// Its id.
    pub id: u8,
    /// Its control table.
    pub table: [u8; 256],
}

impl FakeServo {
    fn u32_at(&self, a: usize) -> u32 {
        u32::from_le_bytes([
            self.table[a],
            self.table[a + 1],
            self.table[a + 2],
            self.table[a + 3],
        ])
    }
    fn torque_on(&self) -> bool {
        self.table[addr::TORQUE_ENABLE] != 0
    }
    fn settle(&mut self) {
        if self.torque_on() {
            let g = self.u32_at(addr::GOAL_POSITION);
            self.table[addr::PRESENT_POSITION..addr::PRESENT_POSITION + 4]
                .copy_from_slice(&g.to_le_bytes());
        }
    }
}

/// The servo model's state (tests inspect and mutate it through [`FakeServos::state`] or
/// [`FakeBus::state`]).
#[derive(Debug, Default)]
pub struct FakeState {
    /// The servos, in id order.
    pub servos: Vec<FakeServo>,
    /// Servos that neither execute nor answer.
    pub silent: HashSet<u8>,
    /// How many of the next status packets to drop (transient timeouts).
    pub drop_next: usize,
    /// How many of the next status packets to send with a corrupted CRC.
    pub corrupt_next: usize,
    /// Line noise sent just before the next status packet (then cleared).
    pub noise_next: Vec<u8>,
    /// Instruction packets received, by instruction byte, in order.
    pub received: Vec<u8>,
    /// Instruction packets that did not decode (bad CRC, impossible length) and were skipped.
    pub rejected: usize,
    /// Status packets waiting to be sent, in order.
    rx: VecDeque<u8>,
    /// Instruction bytes received and not yet decoded.
    inbuf: Vec<u8>,
}

impl FakeState {
    /// The servo with `id`.
    pub fn servo_mut(&mut self, id: u8) -> Option<&mut FakeServo> {
        self.servos.iter_mut().find(|s| s.id == id)
    }
    /// Sets the hardware error status of `id` (0 clears it); a nonzero value turns its torque off.
    pub fn inject_hardware_error(&mut self, id: u8, bits: u8) {
        if let Some(s) = self.servo_mut(id) {
            s.table[addr::HARDWARE_ERROR] = bits;
            if bits != 0 {
                s.table[addr::TORQUE_ENABLE] = 0;
            }
        }
    }
    /// Sets the present position (ticks) of `id`, as if moved by hand.
    pub fn set_present_ticks(&mut self, id: u8, ticks: i32) {
        if let Some(s) = self.servo_mut(id) {
            s.table[addr::PRESENT_POSITION..addr::PRESENT_POSITION + 4]
                .copy_from_slice(&ticks.to_le_bytes());
        }
    }
    /// Feeds instruction bytes as they arrive (any split, any garbage): every complete packet is
    /// executed and its answers queued for [`take_output`](Self::take_output).
    ///
    /// Resynchronisation, as a servo's receiver does it: bytes before a header are skipped; a
    /// complete packet with a bad CRC or an impossible length is counted in
    /// [`rejected`](Self::rejected) and its header skipped; an incomplete packet whose length field
    /// is waiting on more bytes than will come (a corrupt length) is abandoned as soon as a later
    /// header starts a complete, valid packet.
    pub fn feed(&mut self, data: &[u8]) {
        self.inbuf.extend_from_slice(data);
        loop {
            let buf = std::mem::take(&mut self.inbuf);
            match packet::decode(&buf) {
                Ok(Some((raw, used))) => {
                    self.inbuf = buf.get(used..).unwrap_or(&[]).to_vec();
                    self.handle(raw.id, raw.instruction, &raw.params);
                }
                Ok(None) => {
                    match header_at(&buf) {
                        None => {
                            // No header: keep only a tail that may be the start of one.
                            let keep = buf.len().min(packet::HEADER.len() - 1);
                            self.inbuf = buf[buf.len() - keep..].to_vec();
                            break;
                        }
                        Some(start) => match later_valid_packet(&buf, start) {
                            Some(next) => {
                                self.rejected += 1;
                                self.inbuf = buf[next..].to_vec();
                            }
                            None => {
                                self.inbuf = buf[start..].to_vec();
                                break;
                            }
                        },
                    }
                }
                Err(_) => {
                    // A real servo ignores a packet with a bad CRC; drop its header and go on.
                    self.rejected += 1;
                    let skip = header_at(&buf).map_or(buf.len(), |s| s + packet::HEADER.len());
                    self.inbuf = buf.get(skip..).unwrap_or(&[]).to_vec();
                }
            }
        }
    }

    /// Takes every queued status byte (what the servos have sent since the last call).
    pub fn take_output(&mut self) -> Vec<u8> {
        self.rx.drain(..).collect()
    }

    fn respond(&mut self, id: u8, error: u8, params: &[u8]) {
        if self.drop_next > 0 {
            self.drop_next -= 1;
            return;
        }
        let noise = std::mem::take(&mut self.noise_next);
        self.rx.extend(noise);
        let mut pkt = packet::encode_status(id, error, params);
        if self.corrupt_next > 0 {
            self.corrupt_next -= 1;
            let n = pkt.len();
            pkt[n - 1] ^= 0xA5;
        }
        self.rx.extend(pkt);
    }
    fn alert(&self, id: u8) -> u8 {
        self.servos.iter().find(|s| s.id == id).map_or(0, |s| {
            if s.table[addr::HARDWARE_ERROR] != 0 {
                0x80
            } else {
                0
            }
        })
    }
    fn handle(&mut self, id: u8, inst: u8, p: &[u8]) {
        self.received.push(inst);
        let le16 = |i: usize| {
            p.get(i..i + 2)
                .map(|b| usize::from(u16::from_le_bytes([b[0], b[1]])))
        };
        match Instruction::from_byte(inst) {
            Some(Instruction::Ping) => {
                if self.present(id) {
                    let m = FAKE_MODEL_NUMBER.to_le_bytes();
                    let a = self.alert(id);
                    self.respond(id, a, &[m[0], m[1], 0x2E]);
                }
            }
            Some(Instruction::Read) => {
                let (Some(a), Some(n)) = (le16(0), le16(2)) else {
                    return self.respond(id, 5, &[]);
                };
                if !self.present(id) {
                    return;
                }
                let al = self.alert(id);
                match self
                    .servo_mut(id)
                    .and_then(|s| s.table.get(a..a + n).map(<[u8]>::to_vec))
                {
                    Some(data) => self.respond(id, al, &data),
                    None => self.respond(id, al | 4, &[]),
                }
            }
            Some(Instruction::Write) => {
                let Some(a) = le16(0) else { return };
                let data = p[2..].to_vec();
                let ids: Vec<u8> = if id == BROADCAST_ID {
                    self.servos.iter().map(|s| s.id).collect()
                } else {
                    vec![id]
                };
                for t in ids {
                    if !self.present(t) {
                        continue;
                    }
                    let code = self.write_table(t, a, &data);
                    if id != BROADCAST_ID {
                        let al = self.alert(t);
                        self.respond(t, al | code, &[]);
                    }
                }
            }
            Some(Instruction::SyncRead) if id == BROADCAST_ID => {
                let (Some(a), Some(n)) = (le16(0), le16(2)) else {
                    return;
                };
                for &t in p.get(4..).unwrap_or(&[]) {
                    if !self.present(t) {
                        continue;
                    }
                    let al = self.alert(t);
                    match self
                        .servo_mut(t)
                        .and_then(|s| s.table.get(a..a + n).map(<[u8]>::to_vec))
                    {
                        Some(data) => self.respond(t, al, &data),
                        None => self.respond(t, al | 4, &[]),
                    }
                }
            }
            Some(Instruction::SyncWrite) if id == BROADCAST_ID => {
                let (Some(a), Some(n)) = (le16(0), le16(2)) else {
                    return;
                };
                let mut rest = p.get(4..).unwrap_or(&[]);
                while rest.len() > n {
                    let t = rest[0];
                    let data = rest[1..=n].to_vec();
                    if self.present(t) {
                        let _ = self.write_table(t, a, &data);
                    }
                    rest = &rest[n + 1..];
                }
            }
            _ => {
                if id != BROADCAST_ID && self.present(id) {
                    self.respond(id, 2, &[]);
                }
            }
        }
    }
    fn present(&self, id: u8) -> bool {
        !self.silent.contains(&id) && self.servos.iter().any(|s| s.id == id)
    }
    /// Writes into a table; returns the status error code (0 ok).
    fn write_table(&mut self, id: u8, a: usize, data: &[u8]) -> u8 {
        let Some(s) = self.servo_mut(id) else {
            return 0;
        };
        if a + data.len() > s.table.len() {
            return 4;
        }
        let touches = |r: usize| a <= r && r < a + data.len();
        if touches(addr::OPERATING_MODE) && s.torque_on() {
            return 7;
        }
        if touches(addr::TORQUE_ENABLE)
            && s.table[addr::HARDWARE_ERROR] != 0
            && data[addr::TORQUE_ENABLE - a] != 0
        {
            // A servo in shutdown refuses torque until rebooted.
            return 7;
        }
        s.table[a..a + data.len()].copy_from_slice(data);
        s.settle();
        0
    }
}

/// Where the first packet header starts in `buf`.
fn header_at(buf: &[u8]) -> Option<usize> {
    buf.windows(packet::HEADER.len())
        .position(|w| w == packet::HEADER)
}

/// The start of the first header after `start` that begins a complete, valid packet.
fn later_valid_packet(buf: &[u8], start: usize) -> Option<usize> {
    let mut from = start + 1;
    while let Some(off) = buf.get(from..).and_then(header_at) {
        let at = from + off;
        if let Ok(Some(_)) = packet::decode(&buf[at..]) {
            return Some(at);
        }
        from = at + 1;
    }
    None
}

/// A handle on an emulated chain of servos (the model, without a transport); clones share the
/// servos. Give it to [`FakeBus::from_servos`] or [`super::pty::PtyFakeBus::start`].
#[derive(Clone, Debug)]
pub struct FakeServos {
    state: Arc<Mutex<FakeState>>,
}

impl FakeServos {
    /// Servos `ids`, each at present position 2048 (motor 180°, joint zero), torque off.
    pub fn new(ids: &[u8]) -> Self {
        let servos = ids
            .iter()
            .map(|&id| {
                let mut table = [0u8; 256];
                table[7] = id;
                table[addr::PRESENT_POSITION..addr::PRESENT_POSITION + 4]
                    .copy_from_slice(&2048i32.to_le_bytes());
                table[addr::GOAL_POSITION..addr::GOAL_POSITION + 4]
                    .copy_from_slice(&2048i32.to_le_bytes());
                FakeServo { id, table }
            })
            .collect();
        Self {
            state: Arc::new(Mutex::new(FakeState {
                servos,
                ..FakeState::default()
            })),
        }
    }

    /// The 16 servos of a LEAP Hand (ids 0–15).
    pub fn leap() -> Self {
        let ids: Vec<u8> = (0..16).collect();
        Self::new(&ids)
    }

    /// Locks the shared state (a poisoned lock is recovered: the state is plain data).
    pub fn state(&self) -> MutexGuard<'_, FakeState> {
        self.state
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// An emulated Dynamixel bus in process: a [`Bus`] over [`FakeServos`]; clones share the servos
/// (keep one in the test to inject faults).
#[derive(Clone, Debug)]
pub struct FakeBus {
    servos: FakeServos,
}

impl FakeBus {
    /// A bus with servos `ids`, each at present position 2048 (motor 180°, joint zero), torque off.
    pub fn new(ids: &[u8]) -> Self {
        Self::from_servos(FakeServos::new(ids))
    }

    /// The 16 servos of a LEAP Hand (ids 0–15).
    pub fn leap() -> Self {
        Self::from_servos(FakeServos::leap())
    }

    /// An in-process bus on an existing servo model.
    pub fn from_servos(servos: FakeServos) -> Self {
        Self { servos }
    }

    /// The servo model.
    pub fn servos(&self) -> &FakeServos {
        &self.servos
    }

    /// Locks the shared state (a poisoned lock is recovered: the state is plain data).
    pub fn state(&self) -> MutexGuard<'_, FakeState> {
        self.servos.state()
    }
}

impl Bus for FakeBus {
    fn clear_input(&mut self) -> std::io::Result<()> {
        self.state().rx.clear();
        Ok(())
    }

    fn write_all(&mut self, data: &[u8]) -> std::io::Result<()> {
        self.state().feed(data);
        Ok(())
    }

    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize> {
        {
            let mut st = self.state();
            if !st.rx.is_empty() {
                let n = buf.len().min(st.rx.len());
                for (i, b) in st.rx.drain(..n).enumerate() {
                    buf[i] = b;
                }
                return Ok(n);
            }
        }
        std::thread::sleep(timeout);
        Ok(0)
    }
}
