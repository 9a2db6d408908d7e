//! The tracker's settings.

use serde::{Deserialize, Serialize};

use super::MAX_SAMPLES;
use crate::error::SenseError;

/// Tracker settings; every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Edge samples per tag side, about one per pixel row of a 28 px tag (default: 20).
    pub samples_per_edge: usize,
    /// How far from the predicted edge to search, px (default: 3.0): the largest inter-frame motion.
    pub search_px: f64,
    /// Fewest edge samples a side must keep, as a fraction: a tag whose border is partly
    /// hidden is still used while every side keeps this much (default: 0.35).
    pub min_edge_fraction: f64,
    /// Edge samples farther than this from their fitted line are dropped, px (default: 0.5).
    pub outlier_px: f64,
    /// Largest accepted RMS of the kept samples about their lines, px (default: 1.0).
    pub max_edge_rms_px: f64,
    /// Smallest dark-to-bright rise across an edge, DN (default: 8).
    pub min_contrast_dn: f64,
    /// Keep away from the image border, px (default: 3).
    pub border_px: f64,
    /// Width of the white quiet zone printed around each black square, mm (default: 0.2).
    pub quiet_zone_mm: f64,
    /// Correct edge points for the blur of neighbouring edges (default: true).
    pub blur_correction: bool,
    /// Median edge-fit RMS above which a frame is re-measured with matched smoothing, px (default: 0.2).
    pub smooth_above_rms_px: f64,
    /// σ of the smoothing across edges on noisy frames, px (default: 1.5).
    pub noisy_smooth_px: f64,
    /// Remove each tag's apparent growth or shrinkage against the pooled board pose (an edge-location
    /// bias, e.g. from saturated whites) and re-solve (default: true). Needs at least 4 tags.
    pub size_correction: bool,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            samples_per_edge: 20,
            search_px: 3.0,
            min_edge_fraction: 0.35,
            outlier_px: 0.5,
            max_edge_rms_px: 1.0,
            min_contrast_dn: 8.0,
            border_px: 3.0,
            quiet_zone_mm: 0.2,
            blur_correction: true,
            smooth_above_rms_px: 0.2,
            noisy_smooth_px: 1.5,
            size_correction: true,
        }
    }
}

impl TrackerConfig {
    /// Checks every field against its rule; the error names the field.
    pub fn validate(&self) -> Result<(), SenseError> {
        if !(2..=MAX_SAMPLES).contains(&self.samples_per_edge) {
            return Err(SenseError::config(
                "tracker.samples_per_edge",
                self.samples_per_edge,
                "must lie in 2..=32",
            ));
        }
        if !(self.search_px.is_finite() && self.search_px >= 0.5 && self.search_px <= 12.0) {
            return Err(SenseError::config(
                "tracker.search_px",
                self.search_px,
                "must lie in [0.5, 12]",
            ));
        }
        if !(self.min_edge_fraction > 0.0 && self.min_edge_fraction <= 1.0) {
            return Err(SenseError::config(
                "tracker.min_edge_fraction",
                self.min_edge_fraction,
                "must lie in (0, 1]",
            ));
        }
        if !(self.outlier_px.is_finite() && self.outlier_px > 0.0) {
            return Err(SenseError::config(
                "tracker.outlier_px",
                self.outlier_px,
                "must be finite and > 0",
            ));
        }
        if !(self.max_edge_rms_px.is_finite() && self.max_edge_rms_px > 0.0) {
            return Err(SenseError::config(
                "tracker.max_edge_rms_px",
                self.max_edge_rms_px,
                "must be finite and > 0",
            ));
        }
        if !(self.min_contrast_dn.is_finite() && self.min_contrast_dn >= 0.0) {
            return Err(SenseError::config(
                "tracker.min_contrast_dn",
                self.min_contrast_dn,
                "must be finite and ≥ 0",
            ));
        }
        if !(self.border_px.is_finite() && self.border_px >= 0.0) {
            return Err(SenseError::config(
                "tracker.border_px",
                self.border_px,
                "must be finite and ≥ 0",
            ));
        }
        if !(self.smooth_above_rms_px.is_finite() && self.smooth_above_rms_px > 0.0) {
            return Err(SenseError::config(
                "tracker.smooth_above_rms_px",
                self.smooth_above_rms_px,
                "must be finite and > 0",
            ));
        }
        if !(self.noisy_smooth_px.is_finite() && (0.5..=4.0).contains(&self.noisy_smooth_px)) {
            return Err(SenseError::config(
                "tracker.noisy_smooth_px",
                self.noisy_smooth_px,
                "must lie in [0.5, 4]",
            ));
        }
        if !(self.quiet_zone_mm.is_finite()
            && self.quiet_zone_mm > 0.0
            && self.quiet_zone_mm < 10.0)
        {
            return Err(SenseError::config(
                "tracker.quiet_zone_mm",
                self.quiet_zone_mm,
                "must lie in (0, 10)",
            ));
        }
        Ok(())
    }
}
