//! The `sense` pipeline as the CLI drives it: one [`PlateSensor`] over a video of frames, an optional
//! tare over no-contact frames first, and one [`SenseLine`] per frame.

use anyhow::{Context, Result};
use fingereye_sense::{CameraModel, FrameReport, PlateSensor, SensorConfig, TareReference};
use image::GrayImage;
use nalgebra::Isometry3;

use crate::input_files::Board;
use crate::sense_output::SenseLine;

/// One sensing session: a camera, a board and one sensor whose tracking state runs from frame to frame.
pub struct Session {
    sensor: PlateSensor,
    tared: bool,
}

/// What a tare did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TareSummary {
    /// Frames offered.
    pub frames: usize,
    /// Frames with a valid pose, averaged into the reference.
    pub valid: usize,
}

impl Session {
    /// Builds the sensor; fails with the offending field when an input does not validate.
    pub fn new(camera: CameraModel, board: &Board, config: SensorConfig) -> Result<Self> {
        let sensor = PlateSensor::new(camera, board.layout.clone(), board.family.clone(), config)
            .context("setting up the plate sensor")?;
        Ok(Self {
            sensor,
            tared: false,
        })
    }

    /// Processes the next frame.
    pub fn process(&mut self, image: &GrayImage) -> Result<&FrameReport> {
        Ok(self.sensor.process(image)?)
    }

    /// Processes the next frame and builds its JSON line.
    pub fn process_line(&mut self, file: &str, image: &GrayImage) -> Result<SenseLine> {
        let tared = self.tared;
        let report = self.process(image)?;
        Ok(SenseLine::new(file, report, tared))
    }

    /// Starts a tare: forgets the tracking state so the tare frames are a fresh video.
    pub fn begin_tare(&mut self) {
        self.sensor.reset_tracking();
    }

    /// Averages the valid poses collected from the tare frames into the reference, sets it and resets
    /// tracking for the frames that follow.
    pub fn finish_tare(&mut self, poses: &[Isometry3<f64>], frames: usize) -> Result<TareSummary> {
        let reference = TareReference::from_poses(poses).with_context(|| {
            format!(
                "tare: {} of {frames} tare images gave a valid pose",
                poses.len()
            )
        })?;
        self.sensor.set_reference(reference);
        self.sensor.reset_tracking();
        self.tared = true;
        Ok(TareSummary {
            frames,
            valid: poses.len(),
        })
    }

    /// Tares over in-memory frames (the valid poses of `images`, processed in order from a fresh state;
    /// [`PlateSensor::tare`]).
    pub fn tare(&mut self, images: &[GrayImage]) -> Result<TareSummary> {
        let reference = self.sensor.tare(images).context("tare")?;
        let valid = reference.frames;
        self.tared = true;
        Ok(TareSummary {
            frames: images.len(),
            valid,
        })
    }

    /// Whether a tare reference is set (so deformation is reported).
    pub fn is_tared(&self) -> bool {
        self.tared
    }

    /// The sensor, for timing statistics and configuration.
    pub fn sensor(&self) -> &PlateSensor {
        &self.sensor
    }

    /// The sensor, mutably (e.g. to reset tracking).
    pub fn sensor_mut(&mut self) -> &mut PlateSensor {
        &mut self.sensor
    }
}
