//! The joint vector a robot reads and is commanded with, as its devices declare it.
//!
//! Each device names its joints ([`JointGroup`]); a robot's [`JointLayout`] is its devices' groups in
//! order (arm first, then hand, on the xArm7 + LEAP rig). The same layout names the recorded
//! `obs/joint_pos` and `action` components and cuts an action into each device's command, so the
//! dataset and the driver cannot disagree on where the hand's joints start.

use std::ops::Range;

/// One device's share of a joint vector: its name and its joints' names, in command order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JointGroup {
    /// The device, as a dataset's `robot` field names it (`xarm7`, `leap_hand`).
    pub device: String,
    /// Its joints, in the order the driver reads and commands them.
    pub joints: Vec<String>,
}

impl JointGroup {
    /// A group of `count` joints named `{prefix}{first}`, `{prefix}{first + 1}`, ...
    pub fn numbered(device: &str, prefix: &str, first: usize, count: usize) -> Self {
        Self {
            device: device.to_owned(),
            joints: (first..first + count)
                .map(|j| format!("{prefix}{j}"))
                .collect(),
        }
    }

    /// The LEAP Hand's 16 joints, `leap_0` … `leap_15` in its servo-id order.
    pub fn leap_hand() -> Self {
        Self::numbered("leap_hand", "leap_", 0, 16)
    }

    /// The xArm7's seven joints, `xarm_j1` … `xarm_j7` from the base.
    pub fn xarm7() -> Self {
        Self::numbered("xarm7", "xarm_j", 1, 7)
    }
}

/// An action or joint vector whose length fits no accepted split of the layout.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("a vector of {got} values; this robot ({robot}) takes {accepted:?}")]
pub struct LayoutMismatch {
    /// The vector's length.
    pub got: usize,
    /// The robot, its devices joined by `+`.
    pub robot: String,
    /// The lengths it takes: the whole layout, then without its leading groups.
    pub accepted: Vec<usize>,
}

/// A robot's joint vector: its devices' groups, in order (what LeRobot's robots declare as their
/// `action_features`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JointLayout {
    groups: Vec<JointGroup>,
}

impl JointLayout {
    /// The layout of `groups`, in the order given.
    pub fn new(groups: impl IntoIterator<Item = JointGroup>) -> Self {
        Self {
            groups: groups.into_iter().collect(),
        }
    }

    /// The groups, in order.
    pub fn groups(&self) -> &[JointGroup] {
        &self.groups
    }

    /// Every joint's name, group after group (the components of `obs/joint_pos` and `action`).
    pub fn names(&self) -> Vec<String> {
        self.groups
            .iter()
            .flat_map(|g| g.joints.iter().cloned())
            .collect()
    }

    /// Total number of joints.
    pub fn len(&self) -> usize {
        self.groups.iter().map(|g| g.joints.len()).sum()
    }

    /// Whether the layout has no joints.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The robot's name: its devices joined by `+` (`xarm7+leap_hand`).
    pub fn robot(&self) -> String {
        self.groups
            .iter()
            .map(|g| g.device.as_str())
            .collect::<Vec<_>>()
            .join("+")
    }

    /// Where `device`'s joints sit in the full vector.
    pub fn range(&self, device: &str) -> Option<Range<usize>> {
        let mut start = 0;
        for g in &self.groups {
            let end = start + g.joints.len();
            if g.device == device {
                return Some(start..end);
            }
            start = end;
        }
        None
    }

    /// Cuts `v` into one part per group, in order, without allocating (a control loop calls it every
    /// tick). `v` may leave out leading groups (a hand-only leader driving a rig whose arm holds): those
    /// parts are `None`. Any other length is refused.
    pub fn split<'s, 'a: 's, T>(
        &'s self,
        v: &'a [T],
    ) -> Result<impl Iterator<Item = Option<&'a [T]>> + 's, LayoutMismatch> {
        let skipped = (0..self.groups.len())
            .find(|&k| self.suffix_len(k) == v.len())
            .ok_or_else(|| LayoutMismatch {
                got: v.len(),
                robot: self.robot(),
                accepted: (0..self.groups.len()).map(|k| self.suffix_len(k)).collect(),
            })?;
        let mut rest = v;
        Ok(self.groups.iter().enumerate().map(move |(k, g)| {
            if k < skipped {
                return None;
            }
            let (part, tail) = rest.split_at(g.joints.len());
            rest = tail;
            Some(part)
        }))
    }

    /// Joints in the groups from `k` on.
    fn suffix_len(&self, k: usize) -> usize {
        self.groups[k..].iter().map(|g| g.joints.len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rig() -> JointLayout {
        JointLayout::new([JointGroup::xarm7(), JointGroup::leap_hand()])
    }

    #[test]
    fn names_run_arm_then_hand() {
        let l = rig();
        let names = l.names();
        assert_eq!(l.len(), 23);
        assert_eq!(names.first().map(String::as_str), Some("xarm_j1"));
        assert_eq!(names[6], "xarm_j7");
        assert_eq!(names[7], "leap_0");
        assert_eq!(names.last().map(String::as_str), Some("leap_15"));
        assert_eq!(l.robot(), "xarm7+leap_hand");
        assert_eq!(l.range("leap_hand"), Some(7..23));
        assert_eq!(l.range("xarm7"), Some(0..7));
        assert_eq!(l.range("gripper"), None);
    }

    #[test]
    fn split_cuts_at_group_boundaries() {
        let l = rig();
        let v: Vec<usize> = (0..23).collect();
        let parts: Vec<_> = l.split(&v).expect("full vector").collect();
        assert_eq!(parts[0], Some(&v[..7]));
        assert_eq!(parts[1], Some(&v[7..]));
        // A hand-only action: the arm's part is absent, the hand's is the whole vector.
        let hand: Vec<usize> = (0..16).collect();
        assert_eq!(
            l.split(&hand).expect("hand only").collect::<Vec<_>>(),
            vec![None, Some(&hand[..])]
        );
    }

    #[test]
    fn split_refuses_other_lengths() {
        let l = rig();
        let e = l.split(&[0.0; 20]).err().expect("20 values are refused");
        assert_eq!(e.got, 20);
        assert_eq!(e.accepted, vec![23, 16]);
        assert!(e.to_string().contains("xarm7+leap_hand"), "{e}");
        // Without an arm only the hand's 16 are taken (an empty vector is not a hand command).
        let hand = JointLayout::new([JointGroup::leap_hand()]);
        let e = hand.split(&[0.0; 23]).err().expect("23 values are refused");
        assert_eq!(e.accepted, vec![16]);
        assert!(hand.split::<f32>(&[]).is_err());
    }
}
