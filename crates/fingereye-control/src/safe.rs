//! One owner for leaving the follower safe: whatever ends a run (its normal end, an error returned with
//! `?`, a panic unwinding through it), the arm is stopped and the hand put in its safe state.

use crate::traits::{Arm, DeviceError, Hand};

/// Borrows the hand and the arm a run drives; dropping it leaves the arm safe ([`Arm::go_safe`]) and
/// the hand in its safe state ([`Hand::go_safe`]), once.
pub struct SafeFollower<'a> {
    /// The hand the run drives.
    pub hand: &'a mut dyn Hand,
    /// The arm the run drives.
    pub arm: &'a mut dyn Arm,
    made_safe: bool,
}

impl<'a> SafeFollower<'a> {
    /// Takes charge of `hand` and `arm` for one run.
    pub fn new(hand: &'a mut dyn Hand, arm: &'a mut dyn Arm) -> Self {
        Self {
            hand,
            arm,
            made_safe: false,
        }
    }

    /// Leaves the arm safe, then puts the hand in its safe state (both tried even when the first
    /// fails); the first failure is returned. Later calls, and the drop, do nothing.
    pub fn make_safe(&mut self) -> Result<(), DeviceError> {
        if self.made_safe {
            return Ok(());
        }
        self.made_safe = true;
        let arm = self.arm.go_safe();
        let hand = self.hand.go_safe();
        if let Err(e) = &arm {
            tracing::error!("stopping the arm: {e}");
        }
        if let Err(e) = &hand {
            tracing::error!("putting the hand in its safe state: {e}");
        }
        arm.and(hand)
    }
}

impl Drop for SafeFollower<'_> {
    fn drop(&mut self) {
        // Failures are logged by make_safe: on an exit path there is nothing else to do with them.
        let _ = self.make_safe();
    }
}
