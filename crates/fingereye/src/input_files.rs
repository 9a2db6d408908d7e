//! Loading and validating the command line's input files: camera model, board layout (with its tag
//! family), sensor configuration and images.
//!
//! Each loader has a `*_from_str` / `*_from_bytes` twin that works on the contents, so tests can feed
//! arbitrary input to exactly the code path the CLI uses. Errors name the file and, through the
//! libraries' errors, the offending field.

use std::path::Path;

use anyhow::{Context, Result};
use fingereye_sense::{CameraModel, SensorConfig};
use fingereye_tags::{BoardLayout, TagFamily};
use image::GrayImage;

/// A board layout together with the tag family it names, checked against each other.
#[derive(Clone, Debug)]
pub struct Board {
    /// The layout (SI units inside).
    pub layout: BoardLayout,
    /// The family named by `layout.family`.
    pub family: TagFamily,
}

impl Board {
    /// The built-in FingerEye layout with its tag25h9 family.
    pub fn fingereye_default() -> Result<Self> {
        Self::from_layout(BoardLayout::fingereye_default())
    }

    /// Looks up the layout's family and validates the layout against it.
    pub fn from_layout(layout: BoardLayout) -> Result<Self> {
        let family = TagFamily::by_name(&layout.family)?;
        layout.validate(&family)?;
        Ok(Self { layout, family })
    }

    /// The plate-plane extent of the tags' black squares, (min x, min y, max x, max y) in metres.
    pub fn extent_m(&self) -> [f64; 4] {
        let mut e = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        for t in &self.layout.tags {
            for c in self.layout.corners(t) {
                e[0] = e[0].min(c.x);
                e[1] = e[1].min(c.y);
                e[2] = e[2].max(c.x);
                e[3] = e[3].max(c.y);
            }
        }
        e
    }

    /// One line: tag count, family, tag size and extent in mm.
    pub fn summary(&self) -> String {
        let [x0, y0, x1, y1] = self.extent_m().map(|v| v * 1000.0);
        format!(
            "{} tags, family {}, tag size {:.3} mm, extent x {:.3} .. {:.3} mm, y {:.3} .. {:.3} mm ({:.3} × {:.3} mm)",
            self.layout.tags.len(),
            self.family.name,
            self.layout.tag_size * 1000.0,
            x0,
            x1,
            y0,
            y1,
            x1 - x0,
            y1 - y0
        )
    }
}

/// Parses and validates a camera model from TOML text.
pub fn camera_from_str(text: &str) -> Result<CameraModel> {
    Ok(CameraModel::from_toml_str(text)?)
}

/// Reads, parses and validates a camera model TOML file (the error names the file and the field).
pub fn load_camera(path: &Path) -> Result<CameraModel> {
    Ok(CameraModel::load(path)?)
}

/// Parses a layout from TOML text, looks up its family and validates it.
pub fn board_from_str(text: &str) -> Result<Board> {
    Board::from_layout(BoardLayout::from_toml_str(text)?)
}

/// Reads a layout TOML file, looks up its family and validates it (the error names the file and the
/// field).
pub fn load_board(path: &Path) -> Result<Board> {
    let layout = BoardLayout::load(path)?;
    Board::from_layout(layout).with_context(|| format!("layout {}", path.display()))
}

/// Parses and validates a sensor configuration from TOML text (every field has a default).
pub fn sensor_config_from_str(text: &str) -> Result<SensorConfig> {
    Ok(SensorConfig::from_toml_str(text)?)
}

/// The sensor configuration from `path`, or the defaults when `None`.
pub fn load_sensor_config(path: Option<&Path>) -> Result<SensorConfig> {
    match path {
        None => Ok(SensorConfig::default()),
        Some(path) => {
            let text = read_text(path, "sensor config")?;
            sensor_config_from_str(&text)
                .with_context(|| format!("sensor config {}", path.display()))
        }
    }
}

/// Decodes an encoded image (PNG) and converts it to 8-bit grey (colour by the sensor's BT.601 rule,
/// as the rig and the twin convert theirs).
pub fn gray_from_bytes(bytes: &[u8]) -> Result<GrayImage> {
    let img = image::load_from_memory(bytes).context("decoding image")?;
    Ok(fingereye_sense::gray_from_dynamic(&img))
}

/// Reads an image file and converts it to 8-bit grey (colour by the sensor's BT.601 rule).
pub fn load_gray(path: &Path) -> Result<GrayImage> {
    Ok(fingereye_sense::load_gray(path)?)
}

/// The whole file as text, with the file named in the error.
fn read_text(path: &Path, what: &str) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading {what} {}", path.display()))
}

/// The file name of `path` (its last component), for reports.
pub fn basename(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}
