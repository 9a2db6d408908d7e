//! Process-wide stop requests for the commands that drive hardware: SIGINT, SIGTERM and SIGHUP, and a
//! panic in any thread (policy, sensing, camera), all end the control loop the same way, as a fault: the
//! loop commits or discards the open episode as configured and the environment's drop leaves the arm
//! stopped and the hand in its safe state before the process exits.
//!
//! The signal handler only stores the signal number (an atomic store is async-signal-safe); the loop polls
//! [`stop_cause`] once per tick.

use std::fmt;
use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::Once;

static SIGNAL: AtomicI32 = AtomicI32::new(0);
static PANICKED: AtomicBool = AtomicBool::new(false);
static INSTALL: Once = Once::new();

/// Why the process was asked to stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopCause {
    /// A signal arrived (its number).
    Signal(i32),
    /// A thread panicked.
    Panic,
}

impl StopCause {
    /// The exit status a shell expects for this cause (128 + the signal's number; 1 after a panic).
    pub fn exit_code(self) -> u8 {
        match self {
            Self::Signal(s) => u8::try_from(128 + s).unwrap_or(1),
            Self::Panic => 1,
        }
    }
}

impl fmt::Display for StopCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Signal(s) => write!(f, "{} received", signal_name(*s)),
            Self::Panic => f.write_str("a thread panicked"),
        }
    }
}

fn signal_name(s: i32) -> String {
    match s {
        libc::SIGINT => "SIGINT".into(),
        libc::SIGTERM => "SIGTERM".into(),
        libc::SIGHUP => "SIGHUP".into(),
        other => format!("signal {other}"),
    }
}

/// Turns SIGINT, SIGTERM and SIGHUP into stop requests and marks any panic as one (the previous panic
/// hook still prints the message). Idempotent. Only the hardware commands call it: elsewhere Ctrl-C keeps
/// ending the process at once.
pub fn install() -> std::io::Result<()> {
    let mut result = Ok(());
    INSTALL.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            PANICKED.store(true, Ordering::SeqCst);
            previous(info);
        }));
        for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
            if let Err(e) = handle(sig) {
                result = Err(e);
            }
        }
    });
    result
}

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::SeqCst);
}

#[allow(unsafe_code)]
fn handle(sig: libc::c_int) -> std::io::Result<()> {
    // SAFETY: the handler does one atomic store, which is async-signal-safe; `action` is a zeroed,
    // then fully initialised sigaction that outlives the call; SA_RESTART keeps blocking reads (the
    // key thread) from failing with EINTR.
    let rc = unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
        action.sa_flags = libc::SA_RESTART;
        libc::sigemptyset(&mut action.sa_mask);
        libc::sigaction(sig, &action, std::ptr::null_mut())
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The pending stop request, if any (a signal wins over a panic).
pub fn stop_cause() -> Option<StopCause> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 if PANICKED.load(Ordering::SeqCst) => Some(StopCause::Panic),
        0 => None,
        s => Some(StopCause::Signal(s)),
    }
}

/// Forgets a panic that was caught and served (the loop turned it into a fault), so that it does not
/// also stop the next loop.
pub fn clear_panic() {
    PANICKED.store(false, Ordering::SeqCst);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn causes_name_themselves_and_map_to_shell_exit_codes() {
        assert_eq!(
            StopCause::Signal(libc::SIGTERM).to_string(),
            "SIGTERM received"
        );
        assert_eq!(StopCause::Signal(libc::SIGTERM).exit_code(), 143);
        assert_eq!(StopCause::Signal(libc::SIGINT).exit_code(), 130);
        assert_eq!(StopCause::Panic.exit_code(), 1);
    }
}
