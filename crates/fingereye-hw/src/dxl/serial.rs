//! The real transport: a serial port through `serial2` (raw mode, 8N1, any baud rate).

use std::time::Duration;

use super::Bus;

/// A [`Bus`] on a serial device (the LEAP Hand's U2D2 / FTDI adapter, e.g. `/dev/ttyUSB0`).
///
/// Not exercised by the tests (they need hardware). With FTDI adapters, set the driver's latency
/// timer to 1 ms (`/sys/bus/usb-serial/devices/ttyUSB0/latency_timer`) or every read waits 16 ms.
#[derive(Debug)]
pub struct SerialBus {
    port: serial2::SerialPort,
    timeout: Option<Duration>,
}

impl SerialBus {
    /// Opens `path` at `baud_rate` in raw mode.
    pub fn open(path: &str, baud_rate: u32) -> std::io::Result<Self> {
        let port = serial2::SerialPort::open(path, baud_rate)?;
        Ok(Self {
            port,
            timeout: None,
        })
    }
}

impl Bus for SerialBus {
    fn clear_input(&mut self) -> std::io::Result<()> {
        self.port.discard_input_buffer()
    }

    fn write_all(&mut self, data: &[u8]) -> std::io::Result<()> {
        self.port.write_all(data)
    }

    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize> {
        if self.timeout != Some(timeout) {
            self.port.set_read_timeout(timeout)?;
            self.timeout = Some(timeout);
        }
        match self.port.read(buf) {
            Ok(n) => Ok(n),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::WouldBlock
                        // poll(2) is never restarted after a signal: nothing read, so the caller
                        // reads again until its deadline.
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                Ok(0)
            }
            Err(e) => Err(e),
        }
    }
}
