//! Finding V4L2 capture nodes by USB port path or USB serial, through sysfs (never by `/dev`
//! index, which changes with plug order).
//!
//! `/sys/class/video4linux/videoN/device` links to the USB interface the node belongs to, e.g.
//! `/sys/devices/pci0000:00/0000:00:14.0/usb3/3-8/3-8:1.0`; its parent directory (the first
//! ancestor with an `idVendor` file) is the USB device, whose name is the port path ("3-8") and
//! whose `serial` file holds the serial number. A UVC camera has two nodes (capture and
//! metadata); the capture node has `index` 0. The walk takes its root as an argument so that
//! tests run it against a fake tree.

use super::{CameraConfig, CameraError};
use std::path::{Path, PathBuf};

/// One `/dev/videoN` node as sysfs describes it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VideoNode {
    /// Node name, e.g. "video2".
    pub name: String,
    /// Device file, e.g. `/dev/video2`.
    pub dev_path: PathBuf,
    /// The node's `index` attribute (0 for a UVC camera's capture node), when present.
    pub index: Option<u32>,
    /// The node's `name` attribute (the camera's product name), when present.
    pub label: Option<String>,
    /// The resolved `device` link: the sysfs path of the USB interface.
    pub device_path: PathBuf,
    /// The USB device's name, which is its port path (e.g. "3-8"), when it is a USB device.
    pub usb_port: Option<String>,
    /// The USB device's serial number, when it reports one.
    pub serial: Option<String>,
}

impl VideoNode {
    /// Whether `pattern` names this node's USB port: it must equal one or more whole components
    /// of the device path, so "3-8" matches `.../usb3/3-8/3-8:1.0` but not `.../13-8` or
    /// `.../3-8.1/...`.
    pub fn matches_port(&self, pattern: &str) -> bool {
        let pattern = pattern.trim_matches('/');
        if pattern.is_empty() {
            return false;
        }
        let path = format!("/{}/", self.device_path.to_string_lossy().trim_matches('/'));
        path.contains(&format!("/{pattern}/"))
    }

    /// A one-line description for logs.
    pub fn describe(&self) -> String {
        let mut out = self.dev_path.display().to_string();
        let mut extra = Vec::new();
        if let Some(port) = &self.usb_port {
            extra.push(format!("usb {port}"));
        }
        if let Some(serial) = &self.serial {
            extra.push(format!("serial {serial:?}"));
        }
        if let Some(label) = &self.label {
            extra.push(format!("{label:?}"));
        }
        if !extra.is_empty() {
            out.push_str(&format!(" ({})", extra.join(", ")));
        }
        out
    }
}

fn read_attr(path: &Path) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_owned())
        .filter(|s| !s.is_empty())
}

/// All video nodes under `sysfs_root/class/video4linux`, their device files under `dev_root`,
/// sorted by name.
pub fn list_video_nodes(sysfs_root: &Path, dev_root: &Path) -> Result<Vec<VideoNode>, CameraError> {
    // Compare against the canonical root, since the device links resolve to canonical paths.
    let sysfs_root =
        &std::fs::canonicalize(sysfs_root).unwrap_or_else(|_| sysfs_root.to_path_buf());
    let class = sysfs_root.join("class/video4linux");
    let entries = match std::fs::read_dir(&class) {
        Ok(entries) => entries,
        // No V4L2 devices at all (or no video4linux module loaded).
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(CameraError::io(format!("listing {class:?}"), e)),
    };
    let mut nodes = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| CameraError::io(format!("listing {class:?}"), e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if !name.starts_with("video") {
            continue;
        }
        let dir = entry.path();
        // A node without a `device` link is virtual (e.g. v4l2loopback); skip it.
        let Ok(device_path) = std::fs::canonicalize(dir.join("device")) else {
            continue;
        };
        let usb_device = device_path
            .ancestors()
            .take_while(|p| p.starts_with(sysfs_root) && *p != sysfs_root)
            .find(|p| p.join("idVendor").is_file());
        nodes.push(VideoNode {
            dev_path: dev_root.join(&name),
            index: read_attr(&dir.join("index")).and_then(|s| s.parse().ok()),
            label: read_attr(&dir.join("name")),
            usb_port: usb_device
                .and_then(|p| p.file_name())
                .map(|n| n.to_string_lossy().into_owned()),
            serial: usb_device.and_then(|p| read_attr(&p.join("serial"))),
            device_path,
            name,
        });
    }
    nodes.sort_by_key(|node| natural_key(&node.name));
    Ok(nodes)
}

fn natural_key(name: &str) -> (u64, String) {
    let digits: String = name.chars().filter(char::is_ascii_digit).collect();
    (digits.parse().unwrap_or(u64::MAX), name.to_owned())
}

/// The nodes that match `config`'s `usb_port` and/or `serial`, capture candidates first (index
/// 0, then by name); an error listing what was seen when none match.
pub fn select_nodes(
    nodes: &[VideoNode],
    config: &CameraConfig,
) -> Result<Vec<VideoNode>, CameraError> {
    let mut matching: Vec<VideoNode> = nodes
        .iter()
        .filter(|node| {
            config
                .usb_port
                .as_deref()
                .is_none_or(|port| node.matches_port(port))
        })
        .filter(|node| {
            config
                .serial
                .as_deref()
                .is_none_or(|serial| node.serial.as_deref() == Some(serial))
        })
        .cloned()
        .collect();
    if matching.is_empty() {
        let found = if nodes.is_empty() {
            "no video devices".to_owned()
        } else {
            nodes
                .iter()
                .map(VideoNode::describe)
                .collect::<Vec<_>>()
                .join("; ")
        };
        return Err(CameraError::NotFound {
            camera: config.name.clone(),
            selector: config.selector(),
            found,
        });
    }
    // Stable sort: index 0 (the capture node) first, unknown index after, then metadata nodes.
    matching.sort_by_key(|node| node.index.unwrap_or(u32::MAX / 2));
    Ok(matching)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn port_matching_is_by_whole_components() {
        let node = VideoNode {
            name: "video0".into(),
            dev_path: "/dev/video0".into(),
            index: Some(0),
            label: None,
            device_path: "/sys/devices/pci0000:00/0000:00:14.0/usb3/3-8/3-8:1.0".into(),
            usb_port: Some("3-8".into()),
            serial: None,
        };
        assert!(node.matches_port("3-8"));
        assert!(node.matches_port("3-8:1.0"));
        assert!(node.matches_port("usb3/3-8"));
        assert!(!node.matches_port("3-"));
        assert!(!node.matches_port("13-8"));
        assert!(!node.matches_port("3-8.1"));
        assert!(!node.matches_port(""));
    }
}
