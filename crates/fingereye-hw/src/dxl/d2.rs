//! The real rig's client: the `dynamixel2` crate's [`dynamixel2::Bus`] (on `serial2`) behind our
//! [`ServoLink`] trait, with its errors mapped onto [`DxlError`] (each naming the servo).

use std::path::Path;
use std::time::Duration;

use dynamixel2::instructions::SyncWriteData;
use dynamixel2::{ExpectedCount, InvalidMessage, ReadError, TransferError, WriteError};

use super::packet::{PacketError, BROADCAST_ID};
use super::{DxlError, IntoServoLink, ReadReply, ServoLink};

/// How long `dynamixel2` waits for a status packet beyond its transfer time, ms (fixed by the
/// crate, as in the official SDK; the LEAP config's `timeout_ms` does not apply to this client).
pub const DYNAMIXEL2_TIMEOUT_MS: u64 = 34;

/// Read and write buffer size, bytes: a 16-servo sync write of 4-byte goals is 94 bytes before
/// stuffing, a 16-servo sync read answer 16 × 21; `dynamixel2`'s default is 128.
const BUFFER_LEN: usize = 1024;

/// `dynamixel2`'s Protocol 2.0 client on a serial device.
#[derive(Debug)]
pub struct Dynamixel2Client {
    bus: dynamixel2::Bus<Vec<u8>, Vec<u8>>,
}

impl Dynamixel2Client {
    /// Opens `path` (e.g. `/dev/ttyUSB0`, or a [`super::pty::PtyFakeBus`] slave) at `baud_rate`
    /// in raw 8N1 mode.
    pub fn open(path: impl AsRef<Path>, baud_rate: u32) -> std::io::Result<Self> {
        let bus = dynamixel2::Bus::open_with_buffers(
            path,
            baud_rate,
            vec![0; BUFFER_LEN],
            vec![0; BUFFER_LEN],
        )?;
        Ok(Self { bus })
    }

    /// The underlying `dynamixel2` bus (for instructions the trait does not cover).
    pub fn bus_mut(&mut self) -> &mut dynamixel2::Bus<Vec<u8>, Vec<u8>> {
        &mut self.bus
    }

    /// The baud rate the port was opened at.
    pub fn baud_rate(&self) -> u32 {
        self.bus.baud_rate()
    }
}

impl IntoServoLink for Dynamixel2Client {
    type Link = Self;
    /// `dynamixel2` sets its own per-packet timeout ([`DYNAMIXEL2_TIMEOUT_MS`] plus the transfer
    /// time), so `timeout` is ignored.
    fn into_link(self, _timeout: Duration) -> Self {
        self
    }
}

fn map_write(id: u8, e: WriteError) -> DxlError {
    match e {
        WriteError::DiscardBuffer(io) | WriteError::Write(io) => DxlError::Io(io),
        WriteError::BufferTooSmall(b) => DxlError::Protocol {
            id,
            message: format!(
                "instruction needs a {} byte buffer, the client has {}",
                b.required_size, b.total_size
            ),
        },
    }
}

fn map_read(id: u8, e: ReadError) -> DxlError {
    match e {
        ReadError::Io(io)
            if matches!(
                io.kind(),
                std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
            ) =>
        {
            DxlError::Timeout {
                id,
                timeout_ms: DYNAMIXEL2_TIMEOUT_MS,
            }
        }
        ReadError::Io(io) => DxlError::Io(io),
        ReadError::BufferFull(b) => DxlError::Protocol {
            id,
            message: format!(
                "status packet needs a {} byte buffer, the client has {}",
                b.required_size, b.total_size
            ),
        },
        ReadError::MotorError(m) => DxlError::Servo {
            id,
            code: m.error_number(),
        },
        ReadError::InvalidMessage(m) => match m {
            InvalidMessage::InvalidChecksum(c) => DxlError::Packet {
                id,
                source: PacketError::Crc {
                    got: c.message,
                    computed: c.computed,
                },
            },
            InvalidMessage::InvalidPacketId(p) => DxlError::WrongId {
                expected: id,
                got: p.actual,
            },
            InvalidMessage::InvalidInstruction(i) => DxlError::Packet {
                id,
                source: PacketError::NotStatus(i.actual),
            },
            InvalidMessage::InvalidParameterCount(c) => DxlError::ShortData {
                id,
                expected: match c.expected {
                    ExpectedCount::Exact(n) | ExpectedCount::Max(n) => n,
                },
                got: c.actual,
            },
            InvalidMessage::InvalidHeaderPrefix(h) => DxlError::Protocol {
                id,
                message: format!("bad header prefix {:02X?}", h.actual),
            },
        },
    }
}

fn map_transfer(id: u8, e: TransferError) -> DxlError {
    match e {
        TransferError::WriteError(w) => map_write(id, w),
        TransferError::ReadError(r) => map_read(id, r),
    }
}

impl ServoLink for Dynamixel2Client {
    fn ping(&mut self, id: u8) -> Result<(u16, u8), DxlError> {
        let r = self.bus.ping(id).map_err(|e| map_transfer(id, e))?;
        Ok((r.data.model, r.data.firmware))
    }

    fn read(&mut self, id: u8, address: u16, len: u16) -> Result<ReadReply, DxlError> {
        let r = self
            .bus
            .read(id, address, len)
            .map_err(|e| map_transfer(id, e))?;
        Ok(ReadReply {
            id: r.motor_id,
            data: r.data,
            hardware_alert: r.alert,
        })
    }

    fn write(&mut self, id: u8, address: u16, data: &[u8]) -> Result<bool, DxlError> {
        let r = self
            .bus
            .write(id, address, data)
            .map_err(|e| map_transfer(id, e))?;
        Ok(r.alert)
    }

    fn sync_read(
        &mut self,
        ids: &[u8],
        address: u16,
        len: u16,
    ) -> Result<Vec<ReadReply>, DxlError> {
        // Implementation note: `dynamixel2::Bus::sync_read` drops per-servo errors (it returns the
        // answers it got), so the callback form is used and the first failure is the error.
        let mut out = Vec::with_capacity(ids.len());
        let mut first_err: Option<DxlError> = None;
        let mut k = 0usize;
        self.bus
            .sync_read_cb(ids, address, len, |r| {
                let id = ids.get(k).copied().unwrap_or(BROADCAST_ID);
                k += 1;
                match r {
                    Ok(resp) => out.push(ReadReply {
                        id: resp.motor_id,
                        data: resp.data.to_vec(),
                        hardware_alert: resp.alert,
                    }),
                    Err(e) if first_err.is_none() => {
                        first_err = Some(match map_read(id, e) {
                            // The next servo in the list answered in this one's slot: this one is
                            // missing.
                            DxlError::WrongId { expected, got } if ids.contains(&got) => {
                                DxlError::Timeout {
                                    id: expected,
                                    timeout_ms: DYNAMIXEL2_TIMEOUT_MS,
                                }
                            }
                            other => other,
                        });
                    }
                    Err(_) => {}
                }
            })
            .map_err(|e| map_write(BROADCAST_ID, e))?;
        match first_err {
            Some(e) => Err(e),
            None => Ok(out),
        }
    }

    fn sync_write(&mut self, address: u16, blocks: &[(u8, Vec<u8>)]) -> Result<(), DxlError> {
        let len = blocks.first().map_or(0, |b| b.1.len());
        if let Some((id, d)) = blocks.iter().find(|b| b.1.len() != len) {
            // `dynamixel2` panics on unequal blocks; refuse them here.
            return Err(DxlError::Protocol {
                id: *id,
                message: format!(
                    "sync write block of {} bytes, the first block has {len}",
                    d.len()
                ),
            });
        }
        let count = u16::try_from(len).map_err(|_| DxlError::Protocol {
            id: BROADCAST_ID,
            message: format!("sync write block of {len} bytes is too long"),
        })?;
        self.bus
            .sync_write(
                address,
                count,
                blocks.iter().map(|(id, d)| SyncWriteData {
                    motor_id: *id,
                    data: d.as_slice(),
                }),
            )
            .map_err(|e| map_write(BROADCAST_ID, e))
    }
}
