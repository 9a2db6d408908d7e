//! xArm7 configuration: addresses, timeouts and the safety limits (TOML, SI units, validated with
//! errors that name the field).

use std::f64::consts::TAU;

use serde::{Deserialize, Serialize};

/// Joint limits of the xArm7 (rad), from its URDF (±2π is the URDF's 6.28318530718).
pub const XARM7_LIMITS: [(f64, f64); 7] = [
    (-TAU, TAU),
    (-2.059, 2.0944),
    (-TAU, TAU),
    (-0.19198, 3.927),
    (-TAU, TAU),
    (-1.69297, std::f64::consts::PI),
    (-TAU, TAU),
];

/// xArm7 client configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct XArmConfig {
    /// Controller address (IP or host name).
    pub host: String,
    /// Command port (502).
    pub command_port: u16,
    /// Report port (30001 normal, 30002 rich, 30003 real).
    pub report_port: u16,
    /// TCP connect timeout, ms.
    pub connect_timeout_ms: u64,
    /// Read/write timeout of one command, ms.
    pub io_timeout_ms: u64,
    /// Lower joint limits, rad (7).
    pub joint_lower_rad: Vec<f64>,
    /// Upper joint limits, rad (7).
    pub joint_upper_rad: Vec<f64>,
    /// Largest joint speed a move may ask for, rad/s.
    pub max_joint_speed_rad_s: f64,
    /// Largest joint acceleration a move may ask for, rad/s².
    pub max_joint_acc_rad_s2: f64,
    /// Largest change of a streamed servo target from the previous one (per joint), rad.
    pub max_servo_step_rad: f64,
    /// Largest linear TCP speed, m/s.
    pub max_cartesian_speed_m_s: f64,
    /// Largest angular TCP speed, rad/s.
    pub max_angular_speed_rad_s: f64,
    /// How long the controller keeps each velocity command before it stops by itself, s (> 0: a
    /// watchdog against a silent client).
    pub velocity_duration_s: f64,
    /// Scale a too-fast Cartesian velocity down to the limit instead of refusing it.
    pub clamp_cartesian_velocity: bool,
    /// Lower corner of the allowed TCP box in the base frame, m.
    pub workspace_min_m: [f64; 3],
    /// Upper corner of the allowed TCP box in the base frame, m.
    pub workspace_max_m: [f64; 3],
}

impl Default for XArmConfig {
    fn default() -> Self {
        Self {
            host: "192.168.1.243".into(),
            command_port: 502,
            report_port: crate::xarm::report::port::NORMAL,
            connect_timeout_ms: 2000,
            io_timeout_ms: 1000,
            joint_lower_rad: XARM7_LIMITS.iter().map(|l| l.0).collect(),
            joint_upper_rad: XARM7_LIMITS.iter().map(|l| l.1).collect(),
            // 15°/s, the authors' speed everywhere.
            max_joint_speed_rad_s: 15f64.to_radians(),
            max_joint_acc_rad_s2: 1.0,
            max_servo_step_rad: 0.05,
            // 30 mm/s, the authors' keyboard speed.
            max_cartesian_speed_m_s: 0.03,
            max_angular_speed_rad_s: 0.2,
            // 1.5 × the 0.1 s teleop period, as the authors.
            velocity_duration_s: 0.15,
            clamp_cartesian_velocity: false,
            workspace_min_m: [0.15, -0.4, 0.05],
            workspace_max_m: [0.7, 0.4, 0.6],
        }
    }
}

/// A configuration problem, naming the field.
#[derive(Debug, PartialEq, thiserror::Error)]
#[error("xArm config: {field}: {message}")]
pub struct XArmConfigError {
    /// The field (`(toml)` when the text does not parse).
    pub field: String,
    /// What is wrong.
    pub message: String,
    /// The TOML parser's error when the text does not parse (it names the line and column).
    #[source]
    pub source: Option<Box<toml::de::Error>>,
}

impl XArmConfig {
    /// Parses and validates TOML.
    pub fn from_toml(text: &str) -> Result<Self, XArmConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| XArmConfigError {
            field: "(toml)".into(),
            message: e.message().to_owned(),
            source: Some(Box::new(e)),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), XArmConfigError> {
        let err = |field: &str, message: String| {
            Err(XArmConfigError {
                field: field.into(),
                message,
                source: None,
            })
        };
        if self.host.trim().is_empty() {
            return err("host", "is empty".into());
        }
        if self.connect_timeout_ms == 0 {
            return err("connect_timeout_ms", "must be positive".into());
        }
        if self.io_timeout_ms == 0 {
            return err("io_timeout_ms", "must be positive".into());
        }
        for (name, v) in [
            ("joint_lower_rad", &self.joint_lower_rad),
            ("joint_upper_rad", &self.joint_upper_rad),
        ] {
            if v.len() != 7 {
                return err(name, format!("has {} entries, expected 7", v.len()));
            }
        }
        for j in 0..7 {
            let (lo, hi) = (self.joint_lower_rad[j], self.joint_upper_rad[j]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return err(
                    "joint_lower_rad/joint_upper_rad",
                    format!("joint {}: [{lo}, {hi}] is not a finite interval", j + 1),
                );
            }
        }
        for (name, v) in [
            ("max_joint_speed_rad_s", self.max_joint_speed_rad_s),
            ("max_joint_acc_rad_s2", self.max_joint_acc_rad_s2),
            ("max_servo_step_rad", self.max_servo_step_rad),
            ("max_cartesian_speed_m_s", self.max_cartesian_speed_m_s),
            ("max_angular_speed_rad_s", self.max_angular_speed_rad_s),
            ("velocity_duration_s", self.velocity_duration_s),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return err(name, format!("{v} must be positive and finite"));
            }
        }
        if self.max_joint_speed_rad_s > std::f64::consts::PI {
            return err(
                "max_joint_speed_rad_s",
                format!(
                    "{} exceeds the xArm7's 3.14 rad/s",
                    self.max_joint_speed_rad_s
                ),
            );
        }
        if self.max_cartesian_speed_m_s > 1.0 {
            return err(
                "max_cartesian_speed_m_s",
                format!("{} m/s exceeds 1 m/s", self.max_cartesian_speed_m_s),
            );
        }
        for k in 0..3 {
            let (lo, hi) = (self.workspace_min_m[k], self.workspace_max_m[k]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return err(
                    "workspace_min_m/workspace_max_m",
                    format!(
                        "axis {}: [{lo}, {hi}] is not a finite interval",
                        ["x", "y", "z"][k]
                    ),
                );
            }
        }
        Ok(())
    }

    /// Whether a TCP position lies inside the workspace box.
    pub fn in_workspace(&self, p: &[f64; 3]) -> bool {
        (0..3).all(|k| p[k] >= self.workspace_min_m[k] && p[k] <= self.workspace_max_m[k])
    }

    /// Distance from a position to the workspace box (0 inside), m.
    pub fn workspace_distance(&self, p: &[f64; 3]) -> f64 {
        (0..3)
            .map(|k| {
                (self.workspace_min_m[k] - p[k])
                    .max(p[k] - self.workspace_max_m[k])
                    .max(0.0)
            })
            .map(|d| d * d)
            .sum::<f64>()
            .sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_bound_of_validate_is_checked_at_its_edge() {
        let ok = XArmConfig::default();
        let bad = |edit: &dyn Fn(&mut XArmConfig), field: &str| {
            let mut c = ok.clone();
            edit(&mut c);
            let e = c.validate().expect_err(field);
            assert!(e.field.contains(field), "{field}: {e:?}");
        };
        // A joint interval must be proper on both ends, and finite.
        bad(
            &|c| c.joint_upper_rad[3] = c.joint_lower_rad[3],
            "joint_lower_rad",
        );
        bad(&|c| c.joint_lower_rad[0] = f64::NAN, "joint_lower_rad");
        bad(&|c| c.joint_upper_rad[6] = f64::INFINITY, "joint_lower_rad");
        // The workspace box likewise, per axis.
        bad(
            &|c| c.workspace_max_m[2] = c.workspace_min_m[2],
            "workspace_min_m",
        );
        bad(
            &|c| c.workspace_min_m[1] = f64::NEG_INFINITY,
            "workspace_min_m",
        );
        bad(&|c| c.workspace_max_m[0] = f64::NAN, "workspace_min_m");
        // Speeds: the xArm7's 3.14 rad/s and 1 m/s are allowed, beyond them not.
        let mut c = ok.clone();
        c.max_joint_speed_rad_s = std::f64::consts::PI;
        c.max_cartesian_speed_m_s = 1.0;
        c.validate()
            .expect("the hardware maxima themselves are valid");
        bad(
            &|c| c.max_joint_speed_rad_s = std::f64::consts::PI * (1.0 + 1e-12),
            "max_joint_speed_rad_s",
        );
        bad(
            &|c| c.max_cartesian_speed_m_s = 1.0 + 1e-12,
            "max_cartesian_speed_m_s",
        );
        bad(&|c| c.velocity_duration_s = 0.0, "velocity_duration_s");
    }

    #[test]
    fn workspace_distance_is_the_euclidean_distance_to_the_box() {
        let c = XArmConfig::default(); // x [0.15, 0.7], y [-0.4, 0.4], z [0.05, 0.6]
        assert_eq!(c.workspace_distance(&[0.4, 0.0, 0.3]), 0.0);
        assert!((c.workspace_distance(&[0.8, 0.0, 0.3]) - 0.1).abs() < 1e-12);
        assert!((c.workspace_distance(&[0.4, -0.7, 0.3]) - 0.3).abs() < 1e-12);
        // Beyond a corner: both excesses, as a Euclidean norm (0.3, 0.4 → 0.5).
        assert!((c.workspace_distance(&[1.0, 0.8, 0.3]) - 0.5).abs() < 1e-12);
        assert!((c.workspace_distance(&[0.05, 0.0, -0.05]) - (0.02f64).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn default_is_valid_and_toml_round_trips() {
        let c = XArmConfig::default();
        c.validate().expect("default valid");
        let text = toml::to_string(&c).expect("serialise");
        assert_eq!(XArmConfig::from_toml(&text).expect("parse"), c);
    }

    #[test]
    fn errors_name_the_field() {
        let e = XArmConfig::from_toml("max_cartesian_speed_m_s = -0.1").expect_err("negative");
        assert_eq!(e.field, "max_cartesian_speed_m_s");
        let e = XArmConfig::from_toml("joint_lower_rad = [0.0]").expect_err("short");
        assert_eq!(e.field, "joint_lower_rad");
        let e = XArmConfig::from_toml("workspace_min_m = [1.0, 0.0, 0.0]").expect_err("empty box");
        assert!(e.message.contains("axis x"), "{e}");
        let e = XArmConfig::from_toml("speed = 3").expect_err("unknown key");
        assert_eq!(e.field, "(toml)");
        assert!(XArmConfig::from_toml("max_joint_speed_rad_s = nan").is_err());
    }
}
