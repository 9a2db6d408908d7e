//! The crate's top-level error.

use std::path::PathBuf;

use crate::{camera::CameraError, pnp::PnpError};

/// Anything that can go wrong while setting up or running the sensing pipeline.
#[derive(Debug, thiserror::Error)]
pub enum SenseError {
    /// The camera model is malformed or could not be read.
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// The pose solver failed.
    #[error(transparent)]
    Pnp(#[from] PnpError),
    /// The board layout or tag family is malformed.
    #[error(transparent)]
    Tags(#[from] fingereye_tags::TagError),
    /// A configuration's TOML did not parse (the parser names the line, key and expected type).
    #[error("cannot parse {what}: {source}")]
    Toml {
        /// Which configuration.
        what: &'static str,
        /// The parser's error.
        #[source]
        source: Box<toml::de::Error>,
    },
    /// A configuration value is out of range.
    #[error("invalid configuration: `{field}` = {value}: {rule}")]
    Config {
        /// The offending field, dotted path.
        field: &'static str,
        /// The value as given.
        value: String,
        /// What the value must satisfy.
        rule: &'static str,
    },
    /// The image does not match the camera model's size.
    #[error("image is {got_w}×{got_h} px but the camera model is {want_w}×{want_h} px")]
    ImageSize {
        /// Width of the image.
        got_w: u32,
        /// Height of the image.
        got_h: u32,
        /// Width of the camera model.
        want_w: u32,
        /// Height of the camera model.
        want_h: u32,
    },
    /// A tare was requested over no usable frames.
    #[error("tare needs at least one frame with a valid pose; got {valid} valid of {total}")]
    EmptyTare {
        /// Frames with a valid pose.
        valid: usize,
        /// Frames offered.
        total: usize,
    },
    /// Reading a file failed.
    #[error("reading {path:?}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

impl SenseError {
    /// [`SenseError::ImageSize`] unless `image` is `camera`'s size.
    pub fn check_image_size(
        camera: &crate::CameraModel,
        image: &image::GrayImage,
    ) -> Result<(), Self> {
        if image.width() != camera.width || image.height() != camera.height {
            return Err(Self::ImageSize {
                got_w: image.width(),
                got_h: image.height(),
                want_w: camera.width,
                want_h: camera.height,
            });
        }
        Ok(())
    }

    /// Builds a [`SenseError::Config`] for `field` with `value` violating `rule`.
    pub fn config(field: &'static str, value: impl std::fmt::Display, rule: &'static str) -> Self {
        Self::Config {
            field,
            value: value.to_string(),
            rule,
        }
    }
}
