//! The camera model, defined in `fingereye-camera` (the bottom of the stack) and re-exported here so that
//! sensing code and its users keep one path to it.

pub use fingereye_camera::{CameraError, CameraModel};
