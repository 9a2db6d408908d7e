//! Batched camera rendering for the FingerEye digital twin, with `wgpu` (Vulkan: Mesa lavapipe on a
//! CPU machine, the GPU's own driver where there is one; GL as a fallback).
//!
//! All views of all environments go into one output atlas in one submit with one readback. Each view
//! has the camera model of the sensing pipeline (pinhole + plumb-bob distortion, OpenCV pixel
//! centres): a world pass rasterises the scene with a pinhole wide enough for the lens, and a compose
//! pass maps every output pixel through a per-view lens table computed in f64 by the same
//! [`fingereye_camera::CameraModel`] the sensing pipeline uses. FingerEye views look through their
//! transparent plate: the compose pass intersects sub-pixel rays with the plate plane and blends the
//! printed tag array ([`PlateArt`]) over the world seen through it, so tag corners land exactly where
//! the analytic projection of the layout puts them. On a CPU adapter the views that need no sub-rays
//! (policy-size views, whose print the world pass draws, and plain cameras) are composed on the host
//! from a readback of the world atlas instead, which is several times cheaper than rasterising it.
//!
//! # Quick start
//!
//! [`Renderer::new`] needs a Vulkan adapter (`tests/plate_view.rs` renders the tip view with one); the
//! lens table that ties each view to its camera model is plain CPU work. Every output pixel's ray goes
//! back through the lens onto that pixel, and lands inside the world pass's pinhole image:
//!
//! ```rust
//! use fingereye_camera::CameraModel;
//! use fingereye_render::LensTable;
//! use nalgebra::Vector2;
//!
//! let camera = CameraModel::simulated_tip().scaled(64, 48);
//! let table = LensTable::new(&camera, 1.0);
//! let ([fx, fy, cx, cy], [world_w, world_h]) = (table.world_k, table.world_size);
//! for (i, ray) in table.rays.chunks_exact(4).enumerate() {
//!     let (xn, valid) = (Vector2::new(f64::from(ray[0]), f64::from(ray[1])), ray[2] == 1.0);
//!     let pixel = Vector2::new((i % 64) as f64, (i / 64) as f64);
//!     assert!(valid && (camera.normalized_to_pixel(xn) - pixel).norm() < 1e-3);
//!     let (x, y) = (fx * xn.x + cx, fy * xn.y + cy);
//!     assert!(x >= 0.0 && y >= 0.0 && x <= f64::from(world_w - 1) && y <= f64::from(world_h - 1));
//! }
//! ```

pub mod augment;
mod cpu_compose;
pub mod lens;
pub mod mesh;
pub mod plate;
pub mod renderer;

pub use augment::{augment, box_blur, CameraNoise, NoiseSample};
pub use lens::LensTable;
pub use mesh::{Mesh, Vertex};
pub use plate::{PlateArt, PrintStyle};
pub use renderer::{
    Instance, Light, RenderStats, Renderer, RendererDesc, StageTimes, ViewPose, ViewSpec,
};

/// What can go wrong while rendering.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No GPU or software (lavapipe) adapter could be opened.
    #[error("no wgpu adapter on {backends}: {source} (on a CPU machine install Mesa's Vulkan driver: scripts/setup.sh installs mesa-vulkan-drivers)")]
    NoAdapter {
        /// The backends of the last try (`VULKAN`, `GL`, or all when `WGPU_BACKEND` is set).
        backends: String,
        /// wgpu's reason.
        #[source]
        source: wgpu::RequestAdapterError,
    },
    /// The adapter opened but refused a device with its own limits.
    #[error("the wgpu adapter refused a device: {0}")]
    NoDevice(#[source] wgpu::RequestDeviceError),
    /// A bad description or frame input.
    #[error("render input: {0}")]
    Input(String),
    /// A view's camera model or the plate's board layout is invalid.
    #[error("render input: {what}: {source}")]
    InvalidPart {
        /// Which part (`view tip_index`, `plate layout`).
        what: String,
        /// The camera or tag layer's reason.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The GPU reported an error.
    #[error("gpu: {0}")]
    Gpu(String),
    /// A GPU wait, buffer mapping or readback failed.
    #[error("gpu: {what}: {source}")]
    GpuOp {
        /// What was being done.
        what: &'static str,
        /// wgpu's (or the callback channel's) error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}
