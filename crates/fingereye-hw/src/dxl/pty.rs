//! The emulated servos on a pseudo-terminal: [`PtyFakeBus`] opens a pty pair, serves the servo
//! model ([`FakeServos`]) on the master side from a thread, and exposes the slave path
//! (`/dev/pts/N`) that a client opens like a real serial port (`dynamixel2::Bus::open`, our
//! [`super::SerialBus::open`]).
//!
//! The thread reads instruction bytes as they come (any split, with garbage in between: the model
//! resynchronises, see [`FakeState::feed`]) and writes the status packets back. Every fault of the
//! model stays available while it runs ([`PtyFakeBus::state`]): silent servos, dropped or
//! CRC-corrupted answers, hardware-error bits.
//!
//! Implementation note: the fake keeps its own descriptor of the slave open, so the master never
//! reads end-of-file (EIO) while no client is connected, and the line is set to raw mode before
//! any client opens it (no echo of the status packets back into the instruction stream). A pty
//! accepts any baud rate (including 4,000,000 through `BOTHER`) and ignores it: bytes pass at
//! memory speed. To stop, [`Drop`] raises a flag and writes one byte into the slave, which wakes
//! the blocked read on the master.

use std::fs::File;
use std::io::{Read, Write};
use std::os::fd::OwnedFd;
use std::os::unix::ffi::OsStringExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, MutexGuard};
use std::thread::JoinHandle;

use rustix::fs::{Mode, OFlags};
use rustix::pty::OpenptFlags;
use rustix::termios::{self, OptionalActions};

use super::fake::{FakeServos, FakeState};

/// Setting up the pseudo-terminal failed.
#[derive(Debug, thiserror::Error)]
#[error("Dynamixel pty fake: {step}: {source}")]
pub struct PtyError {
    /// What was being done (e.g. "opening the pty master").
    pub step: &'static str,
    /// The OS error.
    #[source]
    pub source: std::io::Error,
}

fn step<T>(step: &'static str, r: rustix::io::Result<T>) -> Result<T, PtyError> {
    r.map_err(|e| PtyError {
        step,
        source: e.into(),
    })
}

/// Emulated Dynamixel servos answering Protocol 2.0 on a pseudo-terminal.
#[derive(Debug)]
pub struct PtyFakeBus {
    servos: FakeServos,
    path: PathBuf,
    /// The fake's own descriptor of the slave (keeps the line open; used to wake the thread).
    slave: File,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl PtyFakeBus {
    /// Opens a pty pair and starts serving `servos` on it.
    pub fn start(servos: FakeServos) -> Result<Self, PtyError> {
        let master = step(
            "opening the pty master",
            rustix::pty::openpt(OpenptFlags::RDWR | OpenptFlags::NOCTTY | OpenptFlags::CLOEXEC),
        )?;
        step("grantpt", rustix::pty::grantpt(&master))?;
        step("unlockpt", rustix::pty::unlockpt(&master))?;
        let name = step("ptsname", rustix::pty::ptsname(&master, Vec::new()))?;
        let path = PathBuf::from(<std::ffi::OsString as OsStringExt>::from_vec(
            name.into_bytes(),
        ));
        let slave: OwnedFd = step(
            "opening the pty slave",
            rustix::fs::open(
                &path,
                OFlags::RDWR | OFlags::NOCTTY | OFlags::CLOEXEC,
                Mode::empty(),
            ),
        )?;
        let mut tio = step("reading the line settings", termios::tcgetattr(&slave))?;
        tio.make_raw();
        step(
            "setting raw mode",
            termios::tcsetattr(&slave, OptionalActions::Now, &tio),
        )?;

        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let servos = servos.clone();
            let stop = Arc::clone(&stop);
            let master = File::from(master);
            std::thread::Builder::new()
                .name("dxl-pty-fake".into())
                .spawn(move || serve(master, &servos, &stop))
                .map_err(|source| PtyError {
                    step: "spawning the server thread",
                    source,
                })?
        };
        Ok(Self {
            servos,
            path,
            slave: File::from(slave),
            stop,
            thread: Some(thread),
        })
    }

    /// The 16 servos of a LEAP Hand (ids 0–15) on a new pty.
    pub fn leap() -> Result<Self, PtyError> {
        Self::start(FakeServos::leap())
    }

    /// The slave device a client opens (e.g. `/dev/pts/3`).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The slave device as a string (for configs that take a port name).
    pub fn port_name(&self) -> String {
        self.path.to_string_lossy().into_owned()
    }

    /// The servo model being served.
    pub fn servos(&self) -> &FakeServos {
        &self.servos
    }

    /// Locks the servo model's state (inspect tables, inject faults).
    pub fn state(&self) -> MutexGuard<'_, FakeState> {
        self.servos.state()
    }
}

impl Drop for PtyFakeBus {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        // Wake the blocked read on the master; if this fails the thread is left detached.
        if self.slave.write_all(&[0]).is_ok() {
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
    }
}

/// The server loop: read instruction bytes from the master, feed the model, write its answers.
fn serve(mut master: File, servos: &FakeServos, stop: &AtomicBool) {
    let mut buf = [0u8; 1024];
    loop {
        let n = match master.read(&mut buf) {
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => {
                if !stop.load(Ordering::SeqCst) {
                    tracing::error!(error = %e, "Dynamixel pty fake: reading the master failed");
                }
                return;
            }
        };
        if stop.load(Ordering::SeqCst) {
            return;
        }
        if n == 0 {
            // No slave open at all (cannot happen while the fake holds one); avoid spinning.
            std::thread::sleep(std::time::Duration::from_millis(1));
            continue;
        }
        let out = {
            let mut st = servos.state();
            st.feed(&buf[..n]);
            st.take_output()
        };
        if !out.is_empty() {
            if let Err(e) = master.write_all(&out) {
                tracing::error!(error = %e, "Dynamixel pty fake: writing the master failed");
                return;
            }
        }
    }
}
