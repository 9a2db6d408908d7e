//! The dataset key vocabulary, written once: every array a FingerEye writer records or a reader looks
//! for, as a typed [`Key`] with its path below `data/`, its component names and unit, and its
//! [`ArraySpec`]. The twin's collector, the rig's recorder, the summary cache, the policy and the
//! episode loop all build their keys here, so a key cannot be spelled two ways.
//!
//! Paths: `action`; `obs/joint_pos`, `obs/joint_read_ns`, `obs/wrist_pos` (robot state);
//! `obs/<camera>/{rgb, summary, capture_ns, seq}` (cameras); `obs/<module>/{delta_l, delta_l_true,
//! delta_l_valid, wrench, sense_capture_ns, tactile, tactile_summary}` (FingerEye modules).

use crate::spec::{ArraySpec, Dtype};

/// Component names of a plate deformation ΔL (translation m, rotation vector rad).
pub const DELTA_L_NAMES: [&str; 6] = ["dx", "dy", "dz", "dthx", "dthy", "dthz"];
/// Unit of ΔL arrays: metres for the first three components, radians for the last three.
pub const DELTA_L_UNIT: &str = "m|rad";
/// Component names of a wrench in the plate frame.
pub const WRENCH_NAMES: [&str; 6] = ["fx", "fy", "fz", "tx", "ty", "tz"];
/// Unit of wrench arrays: newtons for forces, newton-metres for torques.
pub const WRENCH_UNIT: &str = "N|N·m";
/// Component names of the wrist position.
pub const WRIST_NAMES: [&str; 3] = ["x", "y", "z"];

/// One array of a FingerEye dataset.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Key {
    /// `action`: the commanded targets of the step.
    Action,
    /// `obs/joint_pos`: measured joint positions (rad).
    JointPos,
    /// `obs/joint_read_ns`: when the joints were read (CLOCK_MONOTONIC ns, rig only).
    JointReadNs,
    /// `obs/wrist_pos`: the wrist (palm origin) offset from its reference position (m, twin only).
    WristPos,
    /// `obs/<camera>/rgb`: a camera's image `[h, w, 3]` u8.
    Rgb(String),
    /// `obs/<camera>/summary`: a camera's frozen-backbone summary (derived by the cache).
    Summary(String),
    /// `obs/<camera>/capture_ns`: the capture stamp of the recorded frame (rig only).
    CaptureNs(String),
    /// `obs/<camera>/seq`: the sequence number of the recorded frame (rig only).
    Seq(String),
    /// `obs/<module>/delta_l`: the sensed plate deformation ΔL (NaN when invalid).
    DeltaL(String),
    /// `obs/<module>/delta_l_true`: the twin's true ΔL.
    DeltaLTrue(String),
    /// `obs/<module>/delta_l_valid`: whether the sensed ΔL passed the pipeline's quality gate (u8 0/1).
    DeltaLValid(String),
    /// `obs/<module>/wrench`: the wrench from the plate's calibrated model (NaN when invalid).
    Wrench(String),
    /// `obs/<module>/sense_capture_ns`: capture stamp of the frame the reading came from (rig only).
    SenseCaptureNs(String),
    /// `obs/<module>/tactile`: the W+T tactile map `[rows, cols]` (m, twin only).
    Tactile(String),
    /// `obs/<module>/tactile_summary`: the tactile map's frozen-backbone summary (derived).
    TactileSummary(String),
}

impl Key {
    /// The path below `data/`.
    pub fn path(&self) -> String {
        match self {
            Key::Action => "action".into(),
            Key::JointPos => "obs/joint_pos".into(),
            Key::JointReadNs => "obs/joint_read_ns".into(),
            Key::WristPos => "obs/wrist_pos".into(),
            Key::Rgb(c) => format!("obs/{c}/rgb"),
            Key::Summary(c) => format!("obs/{c}/summary"),
            Key::CaptureNs(c) => format!("obs/{c}/capture_ns"),
            Key::Seq(c) => format!("obs/{c}/seq"),
            Key::DeltaL(m) => format!("obs/{m}/delta_l"),
            Key::DeltaLTrue(m) => format!("obs/{m}/delta_l_true"),
            Key::DeltaLValid(m) => format!("obs/{m}/delta_l_valid"),
            Key::Wrench(m) => format!("obs/{m}/wrench"),
            Key::SenseCaptureNs(m) => format!("obs/{m}/sense_capture_ns"),
            Key::Tactile(m) => format!("obs/{m}/tactile"),
            Key::TactileSummary(m) => format!("obs/{m}/tactile_summary"),
        }
    }

    /// The key a path names, or `None` for a path outside the vocabulary.
    pub fn parse(path: &str) -> Option<Key> {
        match path {
            "action" => return Some(Key::Action),
            "obs/joint_pos" => return Some(Key::JointPos),
            "obs/joint_read_ns" => return Some(Key::JointReadNs),
            "obs/wrist_pos" => return Some(Key::WristPos),
            _ => {}
        }
        let (owner, field) = path.strip_prefix("obs/")?.split_once('/')?;
        if owner.is_empty() || field.contains('/') {
            return None;
        }
        let o = owner.to_owned();
        Some(match field {
            "rgb" => Key::Rgb(o),
            "summary" => Key::Summary(o),
            "capture_ns" => Key::CaptureNs(o),
            "seq" => Key::Seq(o),
            "delta_l" => Key::DeltaL(o),
            "delta_l_true" => Key::DeltaLTrue(o),
            "delta_l_valid" => Key::DeltaLValid(o),
            "wrench" => Key::Wrench(o),
            "sense_capture_ns" => Key::SenseCaptureNs(o),
            "tactile" => Key::Tactile(o),
            "tactile_summary" => Key::TactileSummary(o),
            _ => return None,
        })
    }

    /// The camera of a camera key (`rgb`, `summary`, `capture_ns`, `seq`).
    pub fn camera(&self) -> Option<&str> {
        match self {
            Key::Rgb(c) | Key::Summary(c) | Key::CaptureNs(c) | Key::Seq(c) => Some(c),
            _ => None,
        }
    }

    /// The module of a FingerEye-module key.
    pub fn module(&self) -> Option<&str> {
        match self {
            Key::DeltaL(m)
            | Key::DeltaLTrue(m)
            | Key::DeltaLValid(m)
            | Key::Wrench(m)
            | Key::SenseCaptureNs(m)
            | Key::Tactile(m)
            | Key::TactileSummary(m) => Some(m),
            _ => None,
        }
    }
}

impl std::fmt::Display for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.path())
    }
}

/// `action`.
pub fn action() -> String {
    Key::Action.path()
}

/// `obs/<camera>/rgb`.
pub fn rgb(camera: &str) -> String {
    Key::Rgb(camera.into()).path()
}

/// `obs/<camera>/summary`.
pub fn summary(camera: &str) -> String {
    Key::Summary(camera.into()).path()
}

/// `obs/<module>/delta_l`.
pub fn delta_l(module: &str) -> String {
    Key::DeltaL(module.into()).path()
}

/// `obs/<module>/delta_l_true`.
pub fn delta_l_true(module: &str) -> String {
    Key::DeltaLTrue(module.into()).path()
}

/// `obs/<module>/delta_l_valid`.
pub fn delta_l_valid(module: &str) -> String {
    Key::DeltaLValid(module.into()).path()
}

/// `obs/<module>/wrench`.
pub fn wrench(module: &str) -> String {
    Key::Wrench(module.into()).path()
}

/// `obs/<module>/tactile`.
pub fn tactile(module: &str) -> String {
    Key::Tactile(module.into()).path()
}

/// `obs/<module>/tactile_summary`.
pub fn tactile_summary(module: &str) -> String {
    Key::TactileSummary(module.into()).path()
}

/// `obs/joint_pos`.
pub const JOINT_POS: &str = "obs/joint_pos";
/// `obs/joint_read_ns`.
pub const JOINT_READ_NS: &str = "obs/joint_read_ns";
/// `obs/wrist_pos`.
pub const WRIST_POS: &str = "obs/wrist_pos";
/// `action`.
pub const ACTION: &str = "action";

/// The array layouts of the vocabulary, one constructor per kind of array.
pub mod specs {
    use super::*;

    /// `obs/<camera>/rgb` of `height × width`.
    pub fn rgb(camera: &str, height: u32, width: u32) -> ArraySpec {
        ArraySpec::rgb(super::rgb(camera), u64::from(height), u64::from(width))
    }

    /// `obs/<camera>/capture_ns`.
    pub fn capture_ns(camera: &str) -> ArraySpec {
        ArraySpec::vector(
            Key::CaptureNs(camera.into()).path(),
            Dtype::I64,
            &["capture_ns"],
            "ns",
        )
    }

    /// `obs/<camera>/seq`.
    pub fn seq(camera: &str) -> ArraySpec {
        ArraySpec::vector(Key::Seq(camera.into()).path(), Dtype::I64, &["seq"], "1")
    }

    /// `obs/joint_pos` with one name per joint (rad).
    pub fn joint_pos(names: &[&str]) -> ArraySpec {
        ArraySpec::vector(JOINT_POS, Dtype::F32, names, "rad")
    }

    /// `obs/joint_read_ns`.
    pub fn joint_read_ns() -> ArraySpec {
        ArraySpec::vector(JOINT_READ_NS, Dtype::I64, &["read_ns"], "ns")
    }

    /// `obs/wrist_pos` (m).
    pub fn wrist_pos() -> ArraySpec {
        ArraySpec::vector(WRIST_POS, Dtype::F32, &WRIST_NAMES, "m")
    }

    /// `obs/<module>/delta_l`.
    pub fn delta_l(module: &str) -> ArraySpec {
        ArraySpec::vector(
            super::delta_l(module),
            Dtype::F32,
            &DELTA_L_NAMES,
            DELTA_L_UNIT,
        )
    }

    /// `obs/<module>/delta_l_true`.
    pub fn delta_l_true(module: &str) -> ArraySpec {
        ArraySpec::vector(
            super::delta_l_true(module),
            Dtype::F32,
            &DELTA_L_NAMES,
            DELTA_L_UNIT,
        )
    }

    /// `obs/<module>/delta_l_valid`.
    pub fn delta_l_valid(module: &str) -> ArraySpec {
        ArraySpec::vector(super::delta_l_valid(module), Dtype::U8, &["valid"], "1")
    }

    /// `obs/<module>/wrench`.
    pub fn wrench(module: &str) -> ArraySpec {
        ArraySpec::vector(
            super::wrench(module),
            Dtype::F32,
            &WRENCH_NAMES,
            WRENCH_UNIT,
        )
    }

    /// `obs/<module>/sense_capture_ns`.
    pub fn sense_capture_ns(module: &str) -> ArraySpec {
        ArraySpec::vector(
            Key::SenseCaptureNs(module.into()).path(),
            Dtype::I64,
            &["capture_ns"],
            "ns",
        )
    }

    /// `obs/<module>/tactile`, a `rows × cols` map in metres.
    pub fn tactile(module: &str, rows: u64, cols: u64) -> ArraySpec {
        ArraySpec {
            key: super::tactile(module),
            dtype: Dtype::F32,
            shape: vec![rows, cols],
            names: Vec::new(),
            unit: "m".into(),
            chunk_frames: 64,
        }
    }

    /// `action` with one name per component.
    pub fn action(names: &[&str], unit: &str) -> ArraySpec {
        ArraySpec::vector(ACTION, Dtype::F32, names, unit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_round_trips_through_its_path() {
        let all = [
            Key::Action,
            Key::JointPos,
            Key::JointReadNs,
            Key::WristPos,
            Key::Rgb("index_tip".into()),
            Key::Summary("wrist".into()),
            Key::CaptureNs("wrist".into()),
            Key::Seq("thumb_root".into()),
            Key::DeltaL("index".into()),
            Key::DeltaLTrue("index".into()),
            Key::DeltaLValid("thumb".into()),
            Key::Wrench("thumb".into()),
            Key::SenseCaptureNs("index".into()),
            Key::Tactile("index".into()),
            Key::TactileSummary("thumb".into()),
        ];
        for k in all {
            assert_eq!(Key::parse(&k.path()), Some(k.clone()), "{k}");
        }
    }

    #[test]
    fn paths_are_the_recorded_layout() {
        assert_eq!(rgb("index_tip"), "obs/index_tip/rgb");
        assert_eq!(delta_l("thumb"), "obs/thumb/delta_l");
        assert_eq!(Key::JointPos.path(), JOINT_POS);
        assert_eq!(specs::delta_l("index").names, DELTA_L_NAMES);
        assert_eq!(specs::rgb("wrist", 192, 256).shape, [192, 256, 3]);
    }

    #[test]
    fn foreign_paths_are_not_keys() {
        for p in [
            "obs/proprio",
            "obs//rgb",
            "obs/a/b/rgb",
            "obs/index/colour",
            "actions",
            "",
        ] {
            assert_eq!(Key::parse(p), None, "{p}");
        }
        assert_eq!(
            Key::parse("obs/index_tip/rgb").unwrap().camera(),
            Some("index_tip")
        );
        assert_eq!(
            Key::parse("obs/index/delta_l").unwrap().module(),
            Some("index")
        );
    }
}
