//! The lens abstraction, defined in `fingereye-camera` beside the camera model that implements it.

pub use fingereye_camera::Lens;
