//! Contact wrench from plate deformation: the model F = g(ΔL), its calibration from wrench–deformation
//! pairs, and the sensitivity analysis that turns pose resolution into a minimum detectable wrench.
//!
//! Conventions (`design.md`): ΔL = [δx, δy, δz, δθx, δθy, δθz] (m, rad) and F = [fx, fy, fz, τx, τy, τz]
//! (N, N·m), both in the plate frame. The model is F = K·ΔL + b (+ Q·φ(ΔL) with φ the 21 products
//! ΔL_i·ΔL_j, i ≤ j, for rings that are not linear). Files and CSVs show mm only where their column names
//! say so; everything in memory is SI.

mod fit;
mod model;
mod pairs;
mod sensitivity;
pub mod simulate;

pub use fit::{fit, Calibration, FitOptions, HeldOutPair};
pub use model::{
    quadratic_features, ComponentStats, FitSettings, ModelMetadata, WrenchModel, MODEL_FORMAT,
    QUADRATIC_TERMS,
};
pub use pairs::{read_pairs_csv, write_pairs_csv, CalibrationPair, RowError, CSV_HEADER};
pub use sensitivity::{
    empirical_delta_l_min, min_detectable_wrench, AnalyticSensitivity, SensitivityInputs,
};

use serde::{Deserialize, Serialize};

/// One wrench component, and the loading axis of a calibration trial that loads it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Force along plate x, N.
    Fx,
    /// Force along plate y, N.
    Fy,
    /// Force along plate z (the plate normal, away from the camera), N.
    Fz,
    /// Torque about plate x, N·m.
    Tx,
    /// Torque about plate y, N·m.
    Ty,
    /// Torque about plate z, N·m.
    Tz,
}

impl Axis {
    /// All six, in the order of F.
    pub const ALL: [Axis; 6] = [Axis::Fx, Axis::Fy, Axis::Fz, Axis::Tx, Axis::Ty, Axis::Tz];

    /// Position in F (and of the matching component of ΔL).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The name used in CSVs and on the command line (`fx` … `tz`).
    pub fn name(self) -> &'static str {
        ["fx", "fy", "fz", "tx", "ty", "tz"][self.index()]
    }

    /// The axis called `name` (case-insensitive; `τx` is accepted for `tx`).
    pub fn parse(name: &str) -> Option<Self> {
        let n = name.trim().to_ascii_lowercase().replace('τ', "t");
        Self::ALL.into_iter().find(|a| a.name() == n)
    }

    /// Whether this is a force (else a torque).
    pub fn is_force(self) -> bool {
        self.index() < 3
    }

    /// SI unit of the component.
    pub fn unit(self) -> &'static str {
        if self.is_force() {
            "N"
        } else {
            "N·m"
        }
    }
}

/// Names of the ΔL components, in order.
pub const DEFORMATION_NAMES: [&str; 6] = ["δx", "δy", "δz", "δθx", "δθy", "δθz"];

/// Anything that can go wrong reading, fitting or using a wrench model.
#[derive(Debug, thiserror::Error)]
pub enum WrenchError {
    /// The pairs CSV has the wrong header.
    #[error("pairs CSV header is {found:?}; expected {expected:?}")]
    Header {
        /// The header as read.
        found: String,
        /// The header required.
        expected: String,
    },
    /// Rows of the pairs CSV could not be read.
    #[error("{} bad row(s) in the pairs CSV:\n{}", .errors.len(), RowError::list(.errors))]
    BadRows {
        /// Every bad row, with its line number.
        errors: Vec<RowError>,
    },
    /// An axis has too few pairs for the fit/test split.
    #[error(
        "axis {axis} has {rows} pair(s); at least {needed} are needed per axis \
         ({needed_fit} to fit and {needed_test} to hold out at test fraction {test_fraction})",
        axis = .axis.name()
    )]
    TooFewRows {
        /// The axis.
        axis: Axis,
        /// Pairs found for it.
        rows: usize,
        /// Pairs required.
        needed: usize,
        /// Of those, for fitting.
        needed_fit: usize,
        /// Of those, held out.
        needed_test: usize,
        /// The held-out fraction.
        test_fraction: f64,
    },
    /// Some loading axes have no pairs at all.
    #[error(
        "no pairs load axis {}; a full 6×6 model needs trials on all six axes (fx fy fz tx ty tz)",
        .missing.iter().map(|a| a.name()).collect::<Vec<_>>().join(", ")
    )]
    MissingAxes {
        /// The axes without pairs.
        missing: Vec<Axis>,
    },
    /// The fitting pairs do not determine every coefficient.
    #[error(
        "the fitting pairs determine only {rank} of the {params} coefficients per component{hint}; \
         load more axes or directions, or pass a ridge term"
    )]
    RankDeficient {
        /// Numerical rank of the design.
        rank: usize,
        /// Coefficients per component.
        params: usize,
        /// Which feature is the problem, when one is constant.
        hint: String,
    },
    /// A fit option is out of range.
    #[error("invalid fit option `{field}` = {value}: {rule}")]
    Option {
        /// The option.
        field: &'static str,
        /// Its value.
        value: String,
        /// What it must satisfy.
        rule: &'static str,
    },
    /// The model file is malformed.
    #[error("wrench model: `{field}`: {message}")]
    Model {
        /// The offending field.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The model file is not TOML of the model's shape (the parser names the line and field).
    #[error("wrench model {origin}: {source}")]
    Toml {
        /// The file, or `(text)` for a string.
        origin: String,
        /// The parser's error.
        #[source]
        source: Box<toml::de::Error>,
    },
    /// The model could not be written as TOML.
    #[error("wrench model: writing TOML: {0}")]
    TomlWrite(#[source] toml::ser::Error),
    /// The stiffness cannot be inverted (needed to propagate a pose resolution to a wrench).
    #[error("the model's stiffness K is singular (or nearly: condition {condition:.3e}), so no compliance exists")]
    Singular {
        /// Ratio of largest to smallest singular value.
        condition: f64,
    },
    /// A sensitivity input is out of range.
    #[error("invalid sensitivity input `{field}` = {value}: {rule}")]
    Sensitivity {
        /// The input.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        rule: &'static str,
    },
    /// Reading or writing failed.
    #[error("{context}")]
    Io {
        /// What was being done.
        context: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
}

impl WrenchError {
    fn model(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Model {
            field: field.into(),
            message: message.into(),
        }
    }
}
