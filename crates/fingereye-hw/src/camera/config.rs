//! Per-device camera configuration (TOML), with the authors' rig as presets.

use super::CameraError;
use serde::{Deserialize, Serialize};

/// Which eye of a FingerEye module.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Eye {
    /// The eye that looks at the tag plate (the sensing eye, the one with intrinsics).
    Tip,
    /// The eye at the finger root (a policy image only).
    Root,
}

impl Eye {
    /// The other eye.
    pub fn other(self) -> Eye {
        match self {
            Eye::Tip => Eye::Root,
            Eye::Root => Eye::Tip,
        }
    }
}

/// The compressed pixel format asked of the device.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CaptureFormat {
    /// Motion JPEG (V4L2 `MJPG`), decoded with zune-jpeg.
    #[default]
    Mjpeg,
}

/// How a side-by-side stereo frame splits into its two eyes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StereoConfig {
    /// The eye in the left half of the frame (the other is in the right half).
    pub left: Eye,
    /// Eyes whose image is rotated by 180° after the split (default: none).
    #[serde(default)]
    pub rotate_180: Vec<Eye>,
}

/// One camera device: how to find it and what to ask of it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Name used in logs, status and errors (e.g. "I" for the index module).
    pub name: String,
    /// USB port path of the device, matched against whole components of its sysfs path
    /// (e.g. "3-8" or "3-4:1.0"). Either this or `serial` (or both) must be set.
    pub usb_port: Option<String>,
    /// USB serial number of the device (the `serial` attribute of the USB device).
    pub serial: Option<String>,
    /// Frame width in pixels (default: 1280, both eyes side by side).
    pub width: u32,
    /// Frame height in pixels (default: 480).
    pub height: u32,
    /// Frame rate in frames per second (default: 25).
    pub fps: u32,
    /// Pixel format (default: "mjpeg", the only one supported).
    pub format: CaptureFormat,
    /// Stereo split, for a FingerEye module; absent for a mono camera (default: absent).
    pub stereo: Option<StereoConfig>,
    /// A read that waits longer than this counts as a disconnect, in s (default: 1.0).
    pub read_timeout_s: f64,
    /// Time between reconnection attempts, in s (default: 1.0).
    pub retry_interval_s: f64,
    /// Driver (mmap) buffers; more buffers ride out longer reader stalls (default: 4).
    pub buffers: u32,
}

impl Default for CameraConfig {
    fn default() -> Self {
        // 1280×480 MJPEG at 25 fps: the authors' `default_camera_opts` (reference-impl §1.1).
        CameraConfig {
            name: String::new(),
            usb_port: None,
            serial: None,
            width: 1280,
            height: 480,
            fps: 25,
            format: CaptureFormat::Mjpeg,
            stereo: None,
            read_timeout_s: 1.0,
            retry_interval_s: 1.0,
            buffers: 4,
        }
    }
}

/// The largest dimension a JPEG frame can have.
const MAX_JPEG_DIMENSION: u32 = 65_535;

impl CameraConfig {
    /// A FingerEye module on `usb_port` at the authors' defaults, with the given eye order.
    pub fn fingereye_module(name: &str, usb_port: &str, left: Eye, rotate_180: &[Eye]) -> Self {
        CameraConfig {
            name: name.to_owned(),
            usb_port: Some(usb_port.to_owned()),
            stereo: Some(StereoConfig {
                left,
                rotate_180: rotate_180.to_vec(),
            }),
            ..CameraConfig::default()
        }
    }

    /// The authors' four modules (reference-impl §1.1, `base_settings.yaml`): I on "3-8" as
    /// [root, tip] with both eyes rotated 180°, T on "3-4:1.0", M on "3-7" and R on "3-3" as
    /// [tip, root].
    pub fn reference_rig() -> Vec<CameraConfig> {
        vec![
            Self::fingereye_module("I", "3-8", Eye::Root, &[Eye::Root, Eye::Tip]),
            Self::fingereye_module("T", "3-4:1.0", Eye::Tip, &[]),
            Self::fingereye_module("M", "3-7", Eye::Tip, &[]),
            Self::fingereye_module("R", "3-3", Eye::Tip, &[]),
        ]
    }

    /// Parses one camera's TOML table and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, CameraError> {
        let config: CameraConfig = toml::from_str(text)?;
        config.validate()?;
        Ok(config)
    }

    /// The retry interval as a `Duration` (call after [`CameraConfig::validate`]).
    pub fn retry_interval(&self) -> std::time::Duration {
        std::time::Duration::try_from_secs_f64(self.retry_interval_s)
            .unwrap_or(std::time::Duration::from_secs(1))
    }

    /// The read timeout as a `Duration` (call after [`CameraConfig::validate`]).
    pub fn read_timeout(&self) -> std::time::Duration {
        std::time::Duration::try_from_secs_f64(self.read_timeout_s)
            .unwrap_or(std::time::Duration::from_secs(1))
    }

    /// A short description of how the device is found, e.g. `usb_port "3-8"`.
    pub fn selector(&self) -> String {
        match (&self.usb_port, &self.serial) {
            (Some(port), Some(serial)) => format!("usb_port {port:?} and serial {serial:?}"),
            (Some(port), None) => format!("usb_port {port:?}"),
            (None, Some(serial)) => format!("serial {serial:?}"),
            (None, None) => "nothing (no usb_port or serial)".to_owned(),
        }
    }

    fn invalid(
        &self,
        field: &'static str,
        value: impl ToString,
        rule: impl Into<String>,
    ) -> CameraError {
        CameraError::Config {
            camera: self.name.clone(),
            field,
            value: value.to_string(),
            rule: rule.into(),
        }
    }

    /// Checks every field; the error names the camera, the field, the value and the rule.
    pub fn validate(&self) -> Result<(), CameraError> {
        if self.name.trim().is_empty() {
            return Err(self.invalid("name", format!("{:?}", self.name), "must not be empty"));
        }
        if self.usb_port.is_none() && self.serial.is_none() {
            return Err(self.invalid(
                "usb_port",
                "(missing)",
                "set `usb_port` (e.g. \"3-8\") or `serial` to find the device; /dev indices are not stable",
            ));
        }
        if let Some(port) = &self.usb_port {
            if port.trim().is_empty() || port.starts_with('/') || port.ends_with('/') {
                return Err(self.invalid(
                    "usb_port",
                    format!("{port:?}"),
                    "must be a USB port path such as \"3-8\" or \"3-4:1.0\"",
                ));
            }
        }
        if let Some(serial) = &self.serial {
            if serial.trim().is_empty() {
                return Err(self.invalid("serial", format!("{serial:?}"), "must not be empty"));
            }
        }
        for (field, value) in [("width", self.width), ("height", self.height)] {
            if value == 0 || value > MAX_JPEG_DIMENSION {
                return Err(self.invalid(
                    field,
                    value,
                    format!("must be in 1..={MAX_JPEG_DIMENSION} pixels"),
                ));
            }
        }
        if self.fps == 0 || self.fps > 1000 {
            return Err(self.invalid("fps", self.fps, "must be in 1..=1000"));
        }
        if !(self.read_timeout_s > 0.0 && self.read_timeout_s.is_finite()) {
            return Err(self.invalid(
                "read_timeout_s",
                self.read_timeout_s,
                "must be a finite number of seconds > 0",
            ));
        }
        if !(self.retry_interval_s > 0.0 && self.retry_interval_s.is_finite()) {
            return Err(self.invalid(
                "retry_interval_s",
                self.retry_interval_s,
                "must be a finite number of seconds > 0",
            ));
        }
        if self.buffers < 2 || self.buffers > 32 {
            return Err(self.invalid("buffers", self.buffers, "must be in 2..=32"));
        }
        if let Some(stereo) = &self.stereo {
            if !self.width.is_multiple_of(2) {
                return Err(self.invalid(
                    "width",
                    self.width,
                    "a stereo frame splits at width/2, so the width must be even",
                ));
            }
            for (i, eye) in stereo.rotate_180.iter().enumerate() {
                if stereo.rotate_180[..i].contains(eye) {
                    return Err(self.invalid(
                        "stereo.rotate_180",
                        format!("{:?}", stereo.rotate_180),
                        format!("lists {eye:?} twice"),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_rig_is_valid_and_matches_the_authors() {
        let rig = CameraConfig::reference_rig();
        for cam in &rig {
            cam.validate().unwrap_or_else(|e| panic!("{e}"));
            assert_eq!((cam.width, cam.height, cam.fps), (1280, 480, 25));
        }
        let index = &rig[0];
        assert_eq!(index.usb_port.as_deref(), Some("3-8"));
        let stereo = index
            .stereo
            .as_ref()
            .map(|s| (s.left, s.rotate_180.clone()));
        assert_eq!(stereo, Some((Eye::Root, vec![Eye::Root, Eye::Tip])));
        assert_eq!(rig[1].stereo.as_ref().map(|s| s.left), Some(Eye::Tip));
    }

    #[test]
    fn toml_round_trip() {
        let cam = CameraConfig::reference_rig().remove(0);
        let text = toml::to_string(&cam).unwrap_or_default();
        assert_eq!(CameraConfig::from_toml_str(&text).ok(), Some(cam));
    }
}
