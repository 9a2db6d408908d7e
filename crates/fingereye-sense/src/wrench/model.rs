//! The wrench model F = K·ΔL + b (+ Q·φ(ΔL)) and its TOML file.

use std::path::Path;

use nalgebra::{Matrix6, SMatrix, Vector6};
use serde::{Deserialize, Serialize};

use super::{Axis, WrenchError};
use crate::Deformation;

/// Identifies a wrench model file.
pub const MODEL_FORMAT: &str = "fingereye-wrench-model";
/// Version of the file format this code writes and reads.
const MODEL_VERSION: u32 = 1;
/// Number of quadratic features: the products ΔL_i·ΔL_j with i ≤ j.
pub const QUADRATIC_TERMS: usize = 21;

/// The quadratic features φ(ΔL): ΔL_i·ΔL_j for i ≤ j, ordered (0,0), (0,1), …, (0,5), (1,1), …, (5,5).
pub fn quadratic_features(dl: &[f64; 6]) -> [f64; QUADRATIC_TERMS] {
    let mut out = [0.0; QUADRATIC_TERMS];
    let mut n = 0;
    for i in 0..6 {
        for j in i..6 {
            out[n] = dl[i] * dl[j];
            n += 1;
        }
    }
    out
}

/// The (i, j) pair of quadratic feature `n` (inverse of the order of [`quadratic_features`]).
fn quadratic_pair(n: usize) -> (usize, usize) {
    let mut m = 0;
    for i in 0..6 {
        for j in i..6 {
            if m == n {
                return (i, j);
            }
            m += 1;
        }
    }
    (5, 5)
}

/// A calibrated wrench model. SI: K in N/m, N/rad, N·m/m, N·m/rad by block; b in N, N·m.
#[derive(Clone, Debug, PartialEq)]
pub struct WrenchModel {
    /// Stiffness: rows fx … τz, columns δx … δθz.
    pub k: Matrix6<f64>,
    /// Offset (the wrench read at zero deformation; ideally zero).
    pub b: Vector6<f64>,
    /// Coefficients of the quadratic features (rows fx … τz, columns as [`quadratic_features`]);
    /// `None` for a linear model.
    pub q: Option<SMatrix<f64, 6, QUADRATIC_TERMS>>,
    /// Where the model came from and how well it fits.
    pub metadata: ModelMetadata,
}

/// Provenance and fit quality of a model.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelMetadata {
    /// When the model was fitted, UTC, RFC 3339.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created_utc: Option<String>,
    /// The software that fitted it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub software: Option<String>,
    /// The pairs file it was fitted to.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// SHA-256 of that file, hex.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source_sha256: Option<String>,
    /// Free text (e.g. the module serial, or "simulated ground truth").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// How it was fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit: Option<FitSettings>,
    /// Per-component fit statistics, fx … τz.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub components: Vec<ComponentStats>,
}

/// The settings a model was fitted with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitSettings {
    /// Pairs read.
    pub pairs: usize,
    /// Pairs used for fitting.
    pub pairs_fit: usize,
    /// Pairs held out.
    pub pairs_test: usize,
    /// Held-out fraction per axis.
    pub test_fraction: f64,
    /// Seed of the split.
    pub seed: u64,
    /// Ridge penalty on standardised features (0 = ordinary least squares).
    pub ridge: f64,
    /// Whether the quadratic term was fitted.
    pub quadratic: bool,
}

/// Fit statistics of one wrench component.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ComponentStats {
    /// `fx` … `tz`.
    pub name: String,
    /// `N` or `N·m`.
    pub unit: String,
    /// Coefficient of determination on the held-out pairs.
    pub r2_test: f64,
    /// RMS error on the held-out pairs, in `unit`.
    pub rmse_test: f64,
    /// Coefficient of determination on the fitting pairs.
    pub r2_fit: f64,
    /// RMS error on the fitting pairs, in `unit`.
    pub rmse_fit: f64,
}

/// Units of a model file; SI is written, and the listed alternatives are converted on reading.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Units {
    /// ΔL translations: `m` or `mm`.
    translation: String,
    /// ΔL rotations: `rad` or `mrad`.
    rotation: String,
    /// Forces: `N` or `mN`.
    force: String,
    /// Torques: `N*m` (also `N·m`, `Nm`) or `mN*m`.
    torque: String,
}

impl Units {
    fn si() -> Self {
        Self {
            translation: "m".into(),
            rotation: "rad".into(),
            force: "N".into(),
            torque: "N*m".into(),
        }
    }

    /// SI factors [translation, rotation, force, torque].
    fn factors(&self) -> Result<[f64; 4], WrenchError> {
        let bad = |field: &str, v: &str, allowed: &str| {
            WrenchError::model(
                format!("units.{field}"),
                format!("{v:?} is not a known unit (use {allowed})"),
            )
        };
        let t = match self.translation.as_str() {
            "m" => 1.0,
            "mm" => 1e-3,
            v => return Err(bad("translation", v, "m or mm")),
        };
        let r = match self.rotation.as_str() {
            "rad" => 1.0,
            "mrad" => 1e-3,
            v => return Err(bad("rotation", v, "rad or mrad")),
        };
        let f = match self.force.as_str() {
            "N" => 1.0,
            "mN" => 1e-3,
            v => return Err(bad("force", v, "N or mN")),
        };
        let tq = match self.torque.as_str() {
            "N*m" | "N·m" | "Nm" => 1.0,
            "mN*m" | "mN·m" | "mNm" => 1e-3,
            v => return Err(bad("torque", v, "N*m or mN*m")),
        };
        Ok([t, r, f, tq])
    }
}

/// Linear or quadratic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
enum ModelKind {
    Linear,
    Quadratic,
}

/// The model file as read from disk.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    format: String,
    version: u32,
    kind: ModelKind,
    units: Units,
    /// Rows fx … τz, columns δx … δθz.
    k: Vec<Vec<f64>>,
    b: Vec<f64>,
    #[serde(default)]
    q: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    metadata: ModelMetadata,
}

impl WrenchModel {
    /// A linear model with the given stiffness and offset and empty metadata.
    pub fn linear(k: Matrix6<f64>, b: Vector6<f64>) -> Self {
        Self {
            k,
            b,
            q: None,
            metadata: ModelMetadata::default(),
        }
    }

    /// The reference plate: a coupled SPD stiffness of the size the paper's figures imply (diagonal
    /// 320, 310, 740 N/m and 0.025, 0.012, 0.6 N·m/rad, from F_min / ΔL_min), with the couplings a
    /// compliant ring shows: shear x with tilt about y, shear y with tilt about x (a shear load tilts
    /// the plate), and weaker shear–shear, tilt–tilt and press–twist terms. Zero offset. The default
    /// ground truth of simulated calibration and the default plate of the digital twin.
    pub fn reference() -> Self {
        let d = Vector6::<f64>::new(320.0, 310.0, 740.0, 0.025, 0.012, 0.6);
        let mut corr = Matrix6::<f64>::identity();
        for (i, j, c) in [
            (0, 4, 0.35),
            (1, 3, -0.35),
            (0, 1, 0.08),
            (3, 4, 0.1),
            (2, 5, 0.05),
        ] {
            corr[(i, j)] = c;
            corr[(j, i)] = c;
        }
        Self::linear(
            Matrix6::from_fn(|i, j| corr[(i, j)] * (d[i] * d[j]).sqrt()),
            Vector6::zeros(),
        )
    }

    /// F = g(ΔL) for ΔL = [δx, δy, δz, δθx, δθy, δθz] (m, rad); returns [fx, fy, fz, τx, τy, τz] (N, N·m).
    pub fn predict(&self, dl: &[f64; 6]) -> [f64; 6] {
        let mut f = self.k * Vector6::from_column_slice(dl) + self.b;
        if let Some(q) = &self.q {
            f += q * SMatrix::<f64, QUADRATIC_TERMS, 1>::from_column_slice(&quadratic_features(dl));
        }
        [f[0], f[1], f[2], f[3], f[4], f[5]]
    }

    /// The wrench of a measured deformation.
    pub fn wrench(&self, deformation: &Deformation) -> [f64; 6] {
        self.predict(&deformation.as_array())
    }

    /// ∂F/∂ΔL at ΔL = 0: K (the quadratic term's slope vanishes there). Used for small-signal
    /// sensitivity.
    pub fn stiffness_at_rest(&self) -> Matrix6<f64> {
        self.k
    }

    /// Checks that every coefficient is finite.
    pub fn validate(&self) -> Result<(), WrenchError> {
        if let Some((i, _)) = self.k.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(WrenchError::model(
                format!("k[{}][{}]", i % 6, i / 6),
                "is not finite",
            ));
        }
        if let Some((i, _)) = self.b.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(WrenchError::model(format!("b[{i}]"), "is not finite"));
        }
        if let Some(q) = &self.q {
            if let Some((i, _)) = q.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(WrenchError::model(
                    format!("q[{}][{}]", i % 6, i / 6),
                    "is not finite",
                ));
            }
        }
        Ok(())
    }

    /// The model as TOML (SI units, K row by row).
    pub fn to_toml_string(&self) -> Result<String, WrenchError> {
        /// The tables after the matrices (TOML puts plain values before tables).
        #[derive(Serialize)]
        struct Tail<'a> {
            units: Units,
            metadata: &'a ModelMetadata,
        }
        let kind = if self.q.is_some() {
            "quadratic"
        } else {
            "linear"
        };
        let mut s = format!(
            "# FingerEye wrench model F = K·ΔL + b{}.\n\
             # F = [fx, fy, fz, tx, ty, tz] (N, N*m); ΔL = [dx, dy, dz, rx, ry, rz] (m, rad), plate frame.\n\
             format = \"{MODEL_FORMAT}\"\nversion = {MODEL_VERSION}\nkind = \"{kind}\"\n\n",
            if self.q.is_some() { " + Q·φ(ΔL)" } else { "" },
        );
        // Rows on their own lines, so the file reads as the matrix it is.
        let row = |vals: &mut dyn Iterator<Item = f64>| {
            vals.map(|v| format!("{v:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        s.push_str("# rows fx..tz, columns dx..rz\nk = [\n");
        for r in 0..6 {
            s.push_str(&format!(
                "    [{}],\n",
                row(&mut (0..6).map(|c| self.k[(r, c)]))
            ));
        }
        s.push_str(&format!("]\nb = [{}]\n", row(&mut self.b.iter().copied())));
        if let Some(q) = &self.q {
            s.push_str(
                "# rows fx..tz, columns the products ΔL_i·ΔL_j (i <= j) in row-major order\nq = [\n",
            );
            for r in 0..6 {
                s.push_str(&format!(
                    "    [{}],\n",
                    row(&mut (0..QUADRATIC_TERMS).map(|c| q[(r, c)]))
                ));
            }
            s.push_str("]\n");
        }
        let tail = toml::to_string_pretty(&Tail {
            units: Units::si(),
            metadata: &self.metadata,
        })
        .map_err(WrenchError::TomlWrite)?;
        s.push('\n');
        s.push_str(&tail);
        Ok(s)
    }

    /// Parses and validates a model file: format and version, shapes (K 6×6, b 6, Q 6×21 exactly when
    /// `kind = "quadratic"`), units (converted to SI), finite values.
    pub fn from_toml_str(text: &str) -> Result<Self, WrenchError> {
        let file: ModelFile = toml::from_str(text).map_err(|e| WrenchError::Toml {
            origin: "(text)".into(),
            source: Box::new(e),
        })?;
        if file.format != MODEL_FORMAT {
            return Err(WrenchError::model(
                "format",
                format!("{:?}; expected {MODEL_FORMAT:?}", file.format),
            ));
        }
        if file.version != MODEL_VERSION {
            return Err(WrenchError::model(
                "version",
                format!(
                    "{} is not supported (this build reads {MODEL_VERSION})",
                    file.version
                ),
            ));
        }
        let [st, sr, sf, stq] = file.units.factors()?;
        let dl_scale = [st, st, st, sr, sr, sr];
        let f_scale = [sf, sf, sf, stq, stq, stq];
        let k = rows_to_matrix::<6>("k", &file.k)?;
        if file.b.len() != 6 {
            return Err(WrenchError::model(
                "b",
                format!("has {} entries; expected 6", file.b.len()),
            ));
        }
        let k = Matrix6::from_fn(|r, c| k[(r, c)] * f_scale[r] / dl_scale[c]);
        let b = Vector6::from_fn(|r, _| file.b[r] * f_scale[r]);
        let q = match (file.kind, &file.q) {
            (ModelKind::Linear, None) => None,
            (ModelKind::Linear, Some(_)) => {
                return Err(WrenchError::model(
                    "q",
                    "given, but kind = \"linear\" (set kind = \"quadratic\" or drop q)",
                ))
            }
            (ModelKind::Quadratic, None) => {
                return Err(WrenchError::model(
                    "q",
                    "missing; kind = \"quadratic\" needs it",
                ))
            }
            (ModelKind::Quadratic, Some(rows)) => {
                let q = rows_to_matrix::<QUADRATIC_TERMS>("q", rows)?;
                Some(SMatrix::<f64, 6, QUADRATIC_TERMS>::from_fn(|r, c| {
                    let (i, j) = quadratic_pair(c);
                    q[(r, c)] * f_scale[r] / (dl_scale[i] * dl_scale[j])
                }))
            }
        };
        let model = Self {
            k,
            b,
            q,
            metadata: file.metadata,
        };
        model.validate()?;
        if !model.metadata.components.is_empty() {
            let names: Vec<&str> = model
                .metadata
                .components
                .iter()
                .map(|c| c.name.as_str())
                .collect();
            let want: Vec<&str> = Axis::ALL.iter().map(|a| a.name()).collect();
            if names != want {
                return Err(WrenchError::model(
                    "metadata.components",
                    format!("names are {names:?}; expected {want:?} in that order"),
                ));
            }
        }
        Ok(model)
    }

    /// Reads and validates a model file.
    pub fn load(path: &Path) -> Result<Self, WrenchError> {
        let text = std::fs::read_to_string(path).map_err(|source| WrenchError::Io {
            context: format!("reading the wrench model {}", path.display()),
            source,
        })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            WrenchError::Model { field, message } => WrenchError::Model {
                field: format!("{}: {field}", path.display()),
                message,
            },
            WrenchError::Toml { source, .. } => WrenchError::Toml {
                origin: path.display().to_string(),
                source,
            },
            other => other,
        })
    }
}

/// A 6×C matrix from six rows of C values, or a precise shape error.
fn rows_to_matrix<const C: usize>(
    field: &str,
    rows: &[Vec<f64>],
) -> Result<SMatrix<f64, 6, C>, WrenchError> {
    if rows.len() != 6 {
        return Err(WrenchError::model(
            field,
            format!(
                "has {} rows; expected 6 (fx, fy, fz, tx, ty, tz)",
                rows.len()
            ),
        ));
    }
    for (r, row) in rows.iter().enumerate() {
        if row.len() != C {
            return Err(WrenchError::model(
                format!("{field}[{r}]"),
                format!("has {} entries; expected {C}", row.len()),
            ));
        }
    }
    Ok(SMatrix::from_fn(|r, c| rows[r][c]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_model(quadratic: bool) -> WrenchModel {
        let mut k = Matrix6::from_diagonal(&Vector6::new(320.0, 310.0, 740.0, 0.025, 0.012, 0.6));
        k[(0, 4)] = 0.9;
        k[(4, 0)] = 0.9;
        let mut m = WrenchModel::linear(k, Vector6::new(0.001, 0.0, -0.002, 0.0, 1e-5, 0.0));
        if quadratic {
            m.q = Some(SMatrix::from_fn(|r, c| {
                (r as f64 + 1.0) * 1e3 - c as f64 * 7.0
            }));
        }
        m.metadata.note = Some("test".into());
        m
    }

    #[test]
    fn toml_round_trip_is_exact() {
        for quadratic in [false, true] {
            let m = sample_model(quadratic);
            let text = m.to_toml_string().unwrap();
            let back = WrenchModel::from_toml_str(&text).unwrap();
            assert_eq!(back, m, "{text}");
        }
    }

    #[test]
    fn units_are_converted_to_si() {
        let m = sample_model(true);
        let text = m
            .to_toml_string()
            .unwrap()
            .replace("translation = \"m\"", "translation = \"mm\"")
            .replace("force = \"N\"", "force = \"mN\"");
        let back = WrenchModel::from_toml_str(&text).unwrap();
        // K[fx, δx] was written as 320 and is now read as 320 mN/mm = 320 N/m; K[fx, δθy] as 0.9 mN/rad.
        assert!((back.k[(0, 0)] - 320.0).abs() < 1e-9);
        assert!((back.k[(0, 4)] - 0.9e-3).abs() < 1e-12);
        assert!((back.k[(4, 0)] - 0.9e3).abs() < 1e-9);
        assert!((back.k[(3, 3)] - 0.025).abs() < 1e-15);
        // Quadratic term q[fx, δx·δx]: mN/mm² → ×1e-3/1e-6.
        let q0 = m.q.as_ref().unwrap()[(0, 0)];
        assert!((back.q.as_ref().unwrap()[(0, 0)] - q0 * 1e3).abs() < 1e-6 * q0.abs());
    }

    #[test]
    fn bad_files_name_the_field() {
        let good = sample_model(false).to_toml_string().unwrap();
        let cases = [
            (good.replace("version = 1", "version = 7"), "version"),
            (
                good.replace("kind = \"linear\"", "kind = \"quadratic\""),
                "q",
            ),
            (
                good.replace("torque = \"N*m\"", "torque = \"ft*lb\""),
                "units.torque",
            ),
            (
                good.replace(
                    "format = \"fingereye-wrench-model\"",
                    "format = \"something-else\"",
                ),
                "format",
            ),
        ];
        for (text, field) in cases {
            let err = WrenchModel::from_toml_str(&text).unwrap_err();
            assert!(err.to_string().contains(field), "{field}: {err}");
        }
        // A short row of K.
        let mut m = sample_model(false);
        let mut table: toml::Table = toml::from_str(&m.to_toml_string().unwrap()).unwrap();
        table["k"].as_array_mut().unwrap()[0] = toml::Value::Array(vec![1.0.into(), 2.0.into()]);
        let err = WrenchModel::from_toml_str(&toml::to_string(&table).unwrap()).unwrap_err();
        assert!(err.to_string().contains("k[0]"), "{err}");
        m.k[(2, 3)] = f64::NAN;
        assert!(m.validate().unwrap_err().to_string().contains("k[2][3]"));
    }

    #[test]
    fn quadratic_features_match_their_pairs() {
        let dl = [1.0, 2.0, 3.0, 5.0, 7.0, 11.0];
        let phi = quadratic_features(&dl);
        for (n, v) in phi.iter().enumerate() {
            let (i, j) = quadratic_pair(n);
            assert!(i <= j);
            assert_eq!(*v, dl[i] * dl[j]);
        }
    }
}
