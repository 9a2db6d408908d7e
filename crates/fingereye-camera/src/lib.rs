//! The camera model every FingerEye crate shares: a pinhole camera with OpenCV plumb-bob distortion
//! ([`CameraModel`]), read from and written to TOML, rescaled to another resolution with the pixel-centre
//! convention kept exact ([`CameraModel::scaled`]), and the [`Lens`] trait through which tag detection,
//! sensing and rendering use it.
//!
//! It sits at the bottom of the stack (it depends on nalgebra, serde, toml and thiserror only), so that the
//! dataset spec, the renderer, the twin and the sensing pipeline all carry the same type.
//!
//! # Quick start
//!
//! ```
//! use fingereye_camera::{CameraModel, Lens};
//! use nalgebra::Vector3;
//!
//! let tip = CameraModel::simulated_tip();
//! // A point on the optical axis lands on the principal point.
//! let uv = tip.project(&Vector3::new(0.0, 0.0, 0.01)).ok_or("behind the camera")?;
//! assert!((uv.x - tip.cx).abs() < 1e-12 && (uv.y - tip.cy).abs() < 1e-12);
//! // The same lens at half the resolution sees that point at half the pixel coordinates (centres kept).
//! let half = tip.scaled(tip.width / 2, tip.height / 2);
//! let uv_half = half.project(&Vector3::new(0.0, 0.0, 0.01)).ok_or("behind the camera")?;
//! assert!(((uv_half.x + 0.5) * 2.0 - 0.5 - uv.x).abs() < 1e-12);
//! assert_eq!(half.width(), tip.width / 2);
//! // The TOML form round-trips.
//! assert_eq!(CameraModel::from_toml_str(&tip.to_toml_string())?, tip);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod lens;
pub mod model;

pub use lens::Lens;
pub use model::{CameraError, CameraModel, Undistorter};
