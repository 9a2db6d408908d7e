//! Dynamixel Protocol 2.0: the packet layer ([`packet`]), the transport trait ([`Bus`]), our
//! request/response client with typed errors ([`Dxl`]), the `dynamixel2` crate's client
//! ([`Dynamixel2Client`], what the real rig uses), the [`ServoLink`] trait the LEAP Hand driver
//! ([`leap`]) talks to (implemented by both clients), and the emulated servos for tests ([`fake`],
//! in process; [`pty`], on a pseudo-terminal).

mod d2;
pub mod fake;
pub mod leap;
pub mod packet;
pub mod pty;
mod serial;

pub use d2::{Dynamixel2Client, DYNAMIXEL2_TIMEOUT_MS};
pub use serial::SerialBus;

use std::time::Duration;

use packet::{Instruction, PacketError, StatusPacket, BROADCAST_ID};

/// A byte transport to a chain of Dynamixel servos (a serial port in the real rig, [`fake::FakeBus`]
/// in the tests).
pub trait Bus {
    /// Discards any bytes waiting to be read (called before each request).
    fn clear_input(&mut self) -> std::io::Result<()>;
    /// Writes the whole request.
    fn write_all(&mut self, data: &[u8]) -> std::io::Result<()>;
    /// Reads available bytes into `buf`, waiting at most `timeout` for the first one; `Ok(0)` means
    /// the timeout passed with nothing received.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize>;
}

/// What a Protocol 2.0 transaction can fail with.
#[derive(Debug, thiserror::Error)]
pub enum DxlError {
    /// The transport failed.
    #[error("bus I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// No (complete) status packet from a servo within the timeout.
    #[error("servo {id}: no status packet within {timeout_ms} ms")]
    Timeout {
        /// The servo that did not answer.
        id: u8,
        /// The timeout, ms.
        timeout_ms: u64,
    },
    /// A status packet failed to decode (CRC, length, header).
    #[error("servo {id}: bad status packet: {source}")]
    Packet {
        /// The servo whose answer was expected.
        id: u8,
        /// What was wrong with it.
        source: PacketError,
    },
    /// A status packet came from a different servo than the one expected.
    #[error("expected a status packet from servo {expected}, got one from {got}")]
    WrongId {
        /// The servo expected.
        expected: u8,
        /// The servo that answered.
        got: u8,
    },
    /// The servo reported a processing error (error field bits 0–6).
    #[error("servo {id}: {}", packet::describe_error(*code))]
    Servo {
        /// The servo.
        id: u8,
        /// The error number (1 result fail, 2 instruction, 3 CRC, 4 data range, 5 data length,
        /// 6 data limit, 7 access).
        code: u8,
    },
    /// The client refused or failed a transaction for another reason (buffer too small, bad
    /// header, inconsistent sync-write blocks).
    #[error("servo {id}: {message}")]
    Protocol {
        /// The servo (254 for a broadcast).
        id: u8,
        /// What went wrong.
        message: String,
    },
    /// A status packet carried fewer data bytes than requested.
    #[error("servo {id}: expected {expected} data bytes, got {got}")]
    ShortData {
        /// The servo.
        id: u8,
        /// Bytes requested.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
}

/// One servo's answer to a read: its data and whether its hardware-alert bit was set.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReadReply {
    /// The servo.
    pub id: u8,
    /// The requested bytes, little-endian as in the control table.
    pub data: Vec<u8>,
    /// Bit 7 of the error field: the servo has a hardware error (read register 70 for which).
    pub hardware_alert: bool,
}

/// The Protocol 2.0 transactions the LEAP Hand driver needs: implemented by our [`Dxl`] client
/// over any [`Bus`] and by [`Dynamixel2Client`] (the `dynamixel2` crate).
///
/// Data are the control table's little-endian bytes. Errors name the servo.
pub trait ServoLink {
    /// Pings one servo; returns its model number and firmware version.
    fn ping(&mut self, id: u8) -> Result<(u16, u8), DxlError>;
    /// Reads `len` bytes at `address` of one servo.
    fn read(&mut self, id: u8, address: u16, len: u16) -> Result<ReadReply, DxlError>;
    /// Writes `data` at `address` of one servo (or all with [`BROADCAST_ID`], which gets no
    /// answer); returns whether the servo's hardware-alert bit was set.
    fn write(&mut self, id: u8, address: u16, data: &[u8]) -> Result<bool, DxlError>;
    /// Sync read: `len` bytes at `address` of every servo in `ids`, in that order; the first
    /// servo that fails to answer is the error.
    fn sync_read(&mut self, ids: &[u8], address: u16, len: u16)
        -> Result<Vec<ReadReply>, DxlError>;
    /// Sync write: one block per servo at the same `address` (all blocks the same length); no
    /// answers.
    fn sync_write(&mut self, address: u16, blocks: &[(u8, Vec<u8>)]) -> Result<(), DxlError>;

    /// Writes a 1-byte register; returns the hardware-alert bit.
    fn write_u8(&mut self, id: u8, address: u16, value: u8) -> Result<bool, DxlError> {
        self.write(id, address, &[value])
    }
    /// Writes a 2-byte register; returns the hardware-alert bit.
    fn write_u16(&mut self, id: u8, address: u16, value: u16) -> Result<bool, DxlError> {
        self.write(id, address, &value.to_le_bytes())
    }
}

/// Something the LEAP Hand driver can be built on: a byte [`Bus`] (wrapped in our [`Dxl`]
/// client) or a ready [`ServoLink`] such as [`Dynamixel2Client`].
pub trait IntoServoLink {
    /// The client the driver then talks to.
    type Link: ServoLink + std::fmt::Debug;
    /// Builds the client, with `timeout` per expected status packet where the client takes one.
    fn into_link(self, timeout: Duration) -> Self::Link;
}

impl<B: Bus + std::fmt::Debug> IntoServoLink for B {
    type Link = Dxl<B>;
    fn into_link(self, timeout: Duration) -> Dxl<B> {
        Dxl::new(self, timeout)
    }
}

impl<B: Bus> ServoLink for Dxl<B> {
    fn ping(&mut self, id: u8) -> Result<(u16, u8), DxlError> {
        Dxl::ping(self, id)
    }
    fn read(&mut self, id: u8, address: u16, len: u16) -> Result<ReadReply, DxlError> {
        Dxl::read(self, id, address, len)
    }
    fn write(&mut self, id: u8, address: u16, data: &[u8]) -> Result<bool, DxlError> {
        Dxl::write(self, id, address, data)
    }
    fn sync_read(
        &mut self,
        ids: &[u8],
        address: u16,
        len: u16,
    ) -> Result<Vec<ReadReply>, DxlError> {
        Dxl::sync_read(self, ids, address, len)
    }
    fn sync_write(&mut self, address: u16, blocks: &[(u8, Vec<u8>)]) -> Result<(), DxlError> {
        Dxl::sync_write(self, address, blocks)
    }
}

/// A Protocol 2.0 client over a [`Bus`]: one request, its status packet(s), typed errors.
#[derive(Debug)]
pub struct Dxl<B: Bus> {
    bus: B,
    timeout: Duration,
    rx: Vec<u8>,
}

impl<B: Bus> Dxl<B> {
    /// A client with `timeout` per expected status packet.
    pub fn new(bus: B, timeout: Duration) -> Self {
        Self {
            bus,
            timeout,
            rx: Vec::with_capacity(256),
        }
    }

    /// The transport.
    pub fn bus_mut(&mut self) -> &mut B {
        &mut self.bus
    }

    fn send(&mut self, id: u8, inst: Instruction, params: &[u8]) -> Result<(), DxlError> {
        self.bus.clear_input()?;
        self.rx.clear();
        let pkt = packet::encode_instruction(id, inst, params);
        self.bus.write_all(&pkt)?;
        Ok(())
    }

    /// Receives the next status packet, which must come from `id`.
    fn receive(&mut self, id: u8) -> Result<StatusPacket, DxlError> {
        let deadline = std::time::Instant::now() + self.timeout;
        let mut buf = [0u8; 256];
        loop {
            match packet::decode_status(&self.rx) {
                Ok(Some((status, used))) => {
                    self.rx.drain(..used);
                    if status.id != id {
                        return Err(DxlError::WrongId {
                            expected: id,
                            got: status.id,
                        });
                    }
                    if status.error_code() != 0 {
                        return Err(DxlError::Servo {
                            id,
                            code: status.error_code(),
                        });
                    }
                    return Ok(status);
                }
                Ok(None) => {}
                Err(source) => {
                    // Resynchronise: drop up to and including the bad header.
                    let skip = self.rx.len().min(4);
                    self.rx.drain(..skip);
                    return Err(DxlError::Packet { id, source });
                }
            }
            let now = std::time::Instant::now();
            if now >= deadline {
                return Err(DxlError::Timeout {
                    id,
                    timeout_ms: u64::try_from(self.timeout.as_millis()).unwrap_or(u64::MAX),
                });
            }
            let n = self.bus.read(&mut buf, deadline - now)?;
            self.rx.extend_from_slice(&buf[..n]);
        }
    }

    /// Pings one servo; returns its model number and firmware version.
    pub fn ping(&mut self, id: u8) -> Result<(u16, u8), DxlError> {
        self.send(id, Instruction::Ping, &[])?;
        let st = self.receive(id)?;
        if st.params.len() < 3 {
            return Err(DxlError::ShortData {
                id,
                expected: 3,
                got: st.params.len(),
            });
        }
        Ok((
            u16::from_le_bytes([st.params[0], st.params[1]]),
            st.params[2],
        ))
    }

    /// Reads `len` bytes at `address` of one servo.
    pub fn read(&mut self, id: u8, address: u16, len: u16) -> Result<ReadReply, DxlError> {
        let mut p = address.to_le_bytes().to_vec();
        p.extend_from_slice(&len.to_le_bytes());
        self.send(id, Instruction::Read, &p)?;
        let st = self.receive(id)?;
        reply(st, usize::from(len))
    }

    /// Writes `data` at `address` of one servo (or of all with [`BROADCAST_ID`], which gets no
    /// answer); returns whether the servo's hardware-alert bit was set.
    pub fn write(&mut self, id: u8, address: u16, data: &[u8]) -> Result<bool, DxlError> {
        let mut p = address.to_le_bytes().to_vec();
        p.extend_from_slice(data);
        self.send(id, Instruction::Write, &p)?;
        if id == BROADCAST_ID {
            return Ok(false);
        }
        Ok(self.receive(id)?.hardware_alert())
    }

    /// Sync read: `len` bytes at `address` from every servo in `ids`, one status packet each, in
    /// order.
    pub fn sync_read(
        &mut self,
        ids: &[u8],
        address: u16,
        len: u16,
    ) -> Result<Vec<ReadReply>, DxlError> {
        let mut p = address.to_le_bytes().to_vec();
        p.extend_from_slice(&len.to_le_bytes());
        p.extend_from_slice(ids);
        self.send(BROADCAST_ID, Instruction::SyncRead, &p)?;
        let mut out = Vec::with_capacity(ids.len());
        for &id in ids {
            let st = match self.receive(id) {
                // The next servo in the list answered: this one is missing.
                Err(DxlError::WrongId { expected, got }) if ids.contains(&got) => {
                    return Err(DxlError::Timeout {
                        id: expected,
                        timeout_ms: u64::try_from(self.timeout.as_millis()).unwrap_or(u64::MAX),
                    })
                }
                r => r?,
            };
            out.push(reply(st, usize::from(len))?);
        }
        Ok(out)
    }

    /// Sync write: the same `address`, one data block per servo (all blocks the same length, not
    /// checked here beyond the first); no answers.
    pub fn sync_write(&mut self, address: u16, blocks: &[(u8, Vec<u8>)]) -> Result<(), DxlError> {
        let len = blocks.first().map_or(0, |b| b.1.len());
        let mut p = address.to_le_bytes().to_vec();
        p.extend_from_slice(&u16::try_from(len).unwrap_or(u16::MAX).to_le_bytes());
        for (id, data) in blocks {
            p.push(*id);
            p.extend_from_slice(data);
        }
        self.send(BROADCAST_ID, Instruction::SyncWrite, &p)?;
        Ok(())
    }
}

fn reply(st: StatusPacket, len: usize) -> Result<ReadReply, DxlError> {
    if st.params.len() < len {
        return Err(DxlError::ShortData {
            id: st.id,
            expected: len,
            got: st.params.len(),
        });
    }
    let hardware_alert = st.hardware_alert();
    Ok(ReadReply {
        id: st.id,
        data: st.params[..len].to_vec(),
        hardware_alert,
    })
}
