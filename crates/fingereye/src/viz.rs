//! Live view of the sensing service in rerun (`--features viz`): per module the camera's JPEG as it
//! arrived with the accepted tag corners, the plate pose as a 3-D transform, ΔL and wrench as time series; the
//! hand's joints as time series. To a viewer over gRPC or into an `.rrd` file.

use std::path::Path;

use anyhow::{Context, Result};
use fingereye_hw::camera::Eye;
use fingereye_hw::sensing_service::SensingService;
use image::RgbImage;

/// Where the live view goes.
pub enum VizTarget<'a> {
    /// A running viewer (`rerun`), at its default gRPC address.
    Viewer,
    /// An `.rrd` file (open it later with `rerun FILE.rrd`).
    File(&'a Path),
}

/// A rerun recording stream fed from the sensing service.
pub struct LiveViz {
    rec: rerun::RecordingStream,
    tip: RgbImage,
    last_seq: Vec<Option<u64>>,
}

impl LiveViz {
    /// Opens the stream.
    pub fn open(target: VizTarget<'_>) -> Result<Self> {
        let builder = rerun::RecordingStreamBuilder::new("fingereye");
        let rec = match target {
            VizTarget::Viewer => builder
                .connect_grpc()
                .context("connecting to a rerun viewer (start one with `rerun`)")?,
            VizTarget::File(p) => builder
                .save(p)
                .with_context(|| format!("creating {}", p.display()))?,
        };
        Ok(Self {
            rec,
            tip: RgbImage::new(0, 0),
            last_seq: Vec::new(),
        })
    }

    /// Logs every module's newest reading that was not logged yet.
    pub fn log_sensing(&mut self, sensing: &SensingService) -> Result<()> {
        let n = sensing.module_names().len();
        self.last_seq.resize(n, None);
        for (i, name) in sensing.module_names().iter().enumerate() {
            let (Some(r), Some((frame, corners)), Some(split)) =
                (sensing.reading(i), sensing.snapshot(i), sensing.split(i))
            else {
                continue;
            };
            if self.last_seq[i] == Some(r.seq) {
                continue;
            }
            self.last_seq[i] = Some(r.seq);
            self.rec
                .set_duration_secs("capture", r.capture_ns as f64 * 1e-9);
            // The camera's frame as it arrived (its JPEG, not re-encoded: raw RGB came to ~15 MB/s per
            // module) with the accepted tag corners mapped from the tip eye into it.
            let (w, h) = frame.image.dimensions();
            if !frame.jpeg.is_empty() {
                self.rec.log(
                    format!("{name}/camera"),
                    &rerun::EncodedImage::new(frame.jpeg.clone())
                        .with_media_type(rerun::components::MediaType::jpeg()),
                )?;
            } else if split
                .eye_into(&frame.image, Eye::Tip, &mut self.tip)
                .is_ok()
            {
                // A source without the compressed frame (none today): the decoded tip eye.
                self.rec.log(
                    format!("{name}/camera"),
                    &rerun::Image::from_rgb24(
                        self.tip.as_raw().clone(),
                        [self.tip.width(), self.tip.height()],
                    ),
                )?;
            }
            let pts: Vec<[f32; 2]> = if frame.jpeg.is_empty() {
                corners.clone()
            } else {
                corners
                    .iter()
                    .map(|&p| split.eye_to_frame(Eye::Tip, w, h, p))
                    .collect()
            };
            self.rec
                .log(format!("{name}/camera/corners"), &rerun::Points2D::new(pts))?;
            if let Some(p) = r.camera_from_plate {
                let t = p.translation.vector;
                let q = p.rotation.coords;
                self.rec.log(
                    format!("{name}/plate"),
                    &rerun::Transform3D::from_translation_rotation(
                        [t.x as f32, t.y as f32, t.z as f32],
                        rerun::datatypes::Quaternion::from_xyzw([
                            q.x as f32, q.y as f32, q.z as f32, q.w as f32,
                        ]),
                    ),
                )?;
            }
            if let Some(d) = r.delta_l.map(|d| d.as_array()) {
                for (k, axis) in ["dx_um", "dy_um", "dz_um"].iter().enumerate() {
                    self.rec.log(
                        format!("{name}/delta_l/{axis}"),
                        &rerun::Scalars::new([d[k] * 1e6]),
                    )?;
                }
                for (k, axis) in ["dthx_mrad", "dthy_mrad", "dthz_mrad"].iter().enumerate() {
                    self.rec.log(
                        format!("{name}/delta_l/{axis}"),
                        &rerun::Scalars::new([d[3 + k] * 1e3]),
                    )?;
                }
            }
            if let Some(w) = r.wrench {
                for (k, axis) in ["fx_mN", "fy_mN", "fz_mN"].iter().enumerate() {
                    self.rec.log(
                        format!("{name}/wrench/{axis}"),
                        &rerun::Scalars::new([w[k] * 1e3]),
                    )?;
                }
            }
            self.rec.log(
                format!("{name}/latency_ms"),
                &rerun::Scalars::new([r.latency_ns() as f64 * 1e-6]),
            )?;
        }
        Ok(())
    }

    /// Logs joint positions (rad) under `joints/<i>` at time `t_ns`.
    pub fn log_joints(&mut self, t_ns: u64, q: &[f64]) -> Result<()> {
        self.rec.set_duration_secs("capture", t_ns as f64 * 1e-9);
        for (i, v) in q.iter().enumerate() {
            self.rec
                .log(format!("joints/{i}"), &rerun::Scalars::new([*v]))?;
        }
        Ok(())
    }

    /// Flushes what is buffered (before exit).
    pub fn flush(&self) -> Result<()> {
        self.rec
            .flush_blocking()
            .context("flushing the rerun stream")
    }
}
