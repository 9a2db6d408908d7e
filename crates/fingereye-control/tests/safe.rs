//! The follower guard: a normal end, an error returned with `?`, and a panic each leave the arm stopped
//! and the hand in its safe state exactly once, in that order, and a failing arm does not stop the hand
//! from being made safe.

use std::cell::RefCell;
use std::rc::Rc;

use fingereye_control::{Arm, DeviceError, Hand, SafeFollower};
use nalgebra::Vector3;

type Log = Rc<RefCell<Vec<String>>>;

struct LoggedHand(Log);
struct LoggedArm {
    log: Log,
    stop_fails: bool,
}

impl Hand for LoggedHand {
    fn joint_count(&self) -> usize {
        2
    }
    fn command_positions(&mut self, q: &[f64]) -> Result<(), DeviceError> {
        self.0.borrow_mut().push(format!("hand {q:?}"));
        Ok(())
    }
    fn read_positions(&mut self, out: &mut [f64]) -> Result<(), DeviceError> {
        out.copy_from_slice(&[0.25, 0.5]);
        Ok(())
    }
}

impl Arm for LoggedArm {
    fn command_velocity(&mut self, v: Vector3<f64>) -> Result<(), DeviceError> {
        self.log.borrow_mut().push(format!("arm {:.1}", v.z));
        Ok(())
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.log.borrow_mut().push("arm stop".into());
        if self.stop_fails {
            return Err("controller unreachable".into());
        }
        Ok(())
    }
}

/// Moves the hand and the arm once, then fails if asked, the way a controller's `?` returns early.
fn run(guard: &mut SafeFollower<'_>, fail: bool) -> Result<(), DeviceError> {
    guard.hand.command_positions(&[1.0, 1.0])?;
    guard.arm.command_velocity(Vector3::new(0.0, 0.0, 0.1))?;
    if fail {
        return Err("sensing lost".into());
    }
    Ok(())
}

/// What the devices saw after the guard is gone, the last two entries being the safe sequence: the arm
/// stopped, then the hand told to hold where it is.
fn expect_safe_end(log: &Log) {
    let log = log.borrow();
    assert_eq!(
        log.iter().filter(|e| *e == "arm stop").count(),
        1,
        "{log:?}"
    );
    assert_eq!(
        &log[log.len() - 2..],
        ["arm stop".to_string(), "hand [0.25, 0.5]".to_string()],
        "{log:?}"
    );
}

fn devices(stop_fails: bool) -> (Log, LoggedHand, LoggedArm) {
    let log: Log = Rc::default();
    (
        log.clone(),
        LoggedHand(log.clone()),
        LoggedArm { log, stop_fails },
    )
}

#[test]
fn a_normal_end_and_an_error_return_leave_the_follower_safe_once() {
    for fail in [false, true] {
        let (log, mut hand, mut arm) = devices(false);
        {
            let mut guard = SafeFollower::new(&mut hand, &mut arm);
            assert_eq!(run(&mut guard, fail).is_err(), fail);
        }
        expect_safe_end(&log);
        assert!(log.borrow().contains(&"arm 0.1".to_string()));
    }
}

#[test]
fn a_panic_in_the_run_leaves_the_follower_safe() {
    let (log, mut hand, mut arm) = devices(false);
    let unwound = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let mut guard = SafeFollower::new(&mut hand, &mut arm);
        let _ = run(&mut guard, false);
        panic!("policy thread bug");
    }));
    assert!(unwound.is_err());
    expect_safe_end(&log);
}

#[test]
fn a_failing_arm_stop_still_makes_the_hand_safe_and_is_reported() {
    let (log, mut hand, mut arm) = devices(true);
    let mut guard = SafeFollower::new(&mut hand, &mut arm);
    let err = guard
        .make_safe()
        .expect_err("the arm's failure is returned");
    assert_eq!(err.to_string(), "controller unreachable");
    assert!(
        guard.make_safe().is_ok(),
        "done once: a second call does nothing"
    );
    drop(guard);
    expect_safe_end(&log);
}
