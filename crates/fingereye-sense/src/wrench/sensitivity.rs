//! Minimum detectable deformation and wrench.
//!
//! Analytic (the paper's appendix "Sensitivity Analysis Details"): a corner localised to d_R px on a tag
//! of physical width w_tag seen w_img px wide resolves a translation Δl_min = d_R·w_tag/w_img; a rotation
//! θ moves a point at radius r by the chord 2r·sin(θ/2) px, so Δθ_min = θ·d_R/(2r·sin(θ/2)).
//! Empirical: three standard deviations of ΔL over static frames of our own pipeline.
//!
//! Either is propagated to a wrench through the model's small-signal stiffness K: the minimum detectable
//! load on axis i is the smallest pure i-axis load whose deformation K⁻¹·F exceeds the resolution in
//! at least one component, F_min,i = min_j ΔL_min,j / |(K⁻¹)_ji|. For a decoupled (diagonal) K this is
//! K_ii·ΔL_min,i, the paper's propagation.

use nalgebra::Matrix6;
use serde::Serialize;

use super::WrenchError;

/// The inputs of the analytic sensitivity; defaults are the paper's.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SensitivityInputs {
    /// Sub-pixel corner localisation accuracy d_R, px (default: 0.25).
    pub d_r_px: f64,
    /// Physical tag width w_tag, m (default: 2.0 mm).
    pub w_tag_m: f64,
    /// Observed tag width w_img, px (default: 37).
    pub w_img_px: f64,
    /// Reference rotation θ, rad (default: π/12).
    pub theta_rad: f64,
    /// Radius r of the rotation chord (half the tag's image width), px (default: 18.5).
    pub r_px: f64,
}

impl Default for SensitivityInputs {
    fn default() -> Self {
        Self {
            d_r_px: 0.25,
            w_tag_m: 2.0e-3,
            w_img_px: 37.0,
            theta_rad: std::f64::consts::PI / 12.0,
            r_px: 18.5,
        }
    }
}

/// The analytic minimum detectable deformation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct AnalyticSensitivity {
    /// The inputs used.
    pub inputs: SensitivityInputs,
    /// Δl_min, m.
    pub translation_m: f64,
    /// Δθ_min, rad.
    pub rotation_rad: f64,
}

impl AnalyticSensitivity {
    /// Evaluates the paper's formulas; every input must be finite and positive (θ below 2π).
    pub fn new(inputs: SensitivityInputs) -> Result<Self, WrenchError> {
        let check = |field: &'static str, value: f64| {
            if value > 0.0 && value.is_finite() {
                Ok(())
            } else {
                Err(WrenchError::Sensitivity {
                    field,
                    value,
                    rule: "must be finite and > 0",
                })
            }
        };
        check("d_r_px", inputs.d_r_px)?;
        check("w_tag_m", inputs.w_tag_m)?;
        check("w_img_px", inputs.w_img_px)?;
        check("theta_rad", inputs.theta_rad)?;
        check("r_px", inputs.r_px)?;
        if inputs.theta_rad >= 2.0 * std::f64::consts::PI {
            return Err(WrenchError::Sensitivity {
                field: "theta_rad",
                value: inputs.theta_rad,
                rule: "must be below 2π (the chord vanishes there)",
            });
        }
        let chord_px = 2.0 * inputs.r_px * (inputs.theta_rad / 2.0).sin();
        Ok(Self {
            inputs,
            translation_m: inputs.w_tag_m / inputs.w_img_px * inputs.d_r_px,
            rotation_rad: inputs.theta_rad / chord_px * inputs.d_r_px,
        })
    }

    /// ΔL_min = [Δl, Δl, Δl, Δθ, Δθ, Δθ] (m, rad).
    pub fn delta_l_min(&self) -> [f64; 6] {
        let (t, r) = (self.translation_m, self.rotation_rad);
        [t, t, t, r, r, r]
    }
}

/// Three standard deviations (sample, n − 1) per component of static-frame deformations (m, rad).
/// `None` with fewer than two samples.
pub fn empirical_delta_l_min(samples: &[[f64; 6]]) -> Option<[f64; 6]> {
    if samples.len() < 2 {
        return None;
    }
    let n = samples.len() as f64;
    Some(std::array::from_fn(|c| {
        let mean = samples.iter().map(|s| s[c]).sum::<f64>() / n;
        let var = samples.iter().map(|s| (s[c] - mean).powi(2)).sum::<f64>() / (n - 1.0);
        3.0 * var.sqrt()
    }))
}

/// F_min,i = min_j ΔL_min,j / |(K⁻¹)_ji|: the smallest pure load on axis i whose deformation reaches
/// the resolution in some component (N, N·m). Fails when K is singular.
pub fn min_detectable_wrench(
    k: &Matrix6<f64>,
    delta_l_min: &[f64; 6],
) -> Result<[f64; 6], WrenchError> {
    let sv = k.singular_values();
    let condition = sv.max() / sv.min();
    if !(condition.is_finite() && condition < 1e14) {
        return Err(WrenchError::Singular { condition });
    }
    let compliance = k.try_inverse().ok_or(WrenchError::Singular { condition })?;
    Ok(std::array::from_fn(|i| {
        (0..6)
            .filter(|&j| compliance[(j, i)] != 0.0)
            .map(|j| delta_l_min[j] / compliance[(j, i)].abs())
            .fold(f64::INFINITY, f64::min)
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;

    #[test]
    fn paper_inputs_give_the_paper_resolution() {
        let s = AnalyticSensitivity::new(SensitivityInputs::default()).unwrap();
        // Paper: Δl_min ≈ 0.0135 mm, Δθ_min ≈ 0.0136 rad.
        assert_eq!(format!("{:.4}", s.translation_m * 1e3), "0.0135");
        assert_eq!(format!("{:.4}", s.rotation_rad), "0.0136");
        assert!((s.translation_m - 0.5e-3 / 37.0).abs() < 1e-15);
    }

    #[test]
    fn diagonal_k_propagates_componentwise() {
        // The paper's F_min divided by its ΔL_min gives the implied diagonal stiffness; propagating back
        // must give the paper's F_min.
        let dl = AnalyticSensitivity::new(SensitivityInputs::default())
            .unwrap()
            .delta_l_min();
        let f_paper = [4.30e-3, 4.22e-3, 9.93e-3, 0.32e-3, 0.13e-3, 8.55e-3];
        let k = Matrix6::from_diagonal(&Vector6::from_fn(|i, _| f_paper[i] / dl[i]));
        let f = min_detectable_wrench(&k, &dl).unwrap();
        for i in 0..6 {
            assert!(
                (f[i] - f_paper[i]).abs() < 1e-12,
                "{i}: {} vs {}",
                f[i],
                f_paper[i]
            );
        }
    }

    #[test]
    fn coupling_lowers_the_detectable_load() {
        // A shear load that also tilts the plate is seen first in the tilt when the tilt resolution is
        // the finer one, so F_min drops below the decoupled K_ii·Δl.
        let mut k = Matrix6::from_diagonal(&Vector6::new(300.0, 300.0, 700.0, 0.02, 0.02, 0.6));
        k[(0, 4)] = 0.6;
        k[(4, 0)] = 0.6;
        let dl = [1e-5, 1e-5, 1e-5, 1e-4, 1e-4, 1e-4];
        let f = min_detectable_wrench(&k, &dl).unwrap();
        let c = k.try_inverse().unwrap();
        // Applying the reported F_min on x moves some component exactly to its resolution.
        let mut load = Vector6::zeros();
        load[0] = f[0];
        let d = c * load;
        let reached = (0..6).map(|j| d[j].abs() / dl[j]).fold(0.0, f64::max);
        assert!((reached - 1.0).abs() < 1e-9, "{reached}");
        assert!(f[0] < 300.0 * 1e-5);
    }

    #[test]
    fn empirical_is_three_sigma() {
        let samples: Vec<[f64; 6]> = (0..4)
            .map(|i| {
                let x = [1.0, -1.0, 1.0, -1.0][i];
                [x, 2.0 * x, 0.0, x, x, x]
            })
            .collect();
        let e = empirical_delta_l_min(&samples).unwrap();
        let sigma = (4.0f64 / 3.0).sqrt();
        assert!((e[0] - 3.0 * sigma).abs() < 1e-12);
        assert!((e[1] - 6.0 * sigma).abs() < 1e-12);
        assert_eq!(e[2], 0.0);
        assert!(empirical_delta_l_min(&samples[..1]).is_none());
    }

    #[test]
    fn bad_inputs_and_singular_k_are_errors() {
        let bad = SensitivityInputs {
            w_img_px: 0.0,
            ..SensitivityInputs::default()
        };
        assert!(AnalyticSensitivity::new(bad)
            .unwrap_err()
            .to_string()
            .contains("w_img_px"));
        let mut k = Matrix6::identity();
        k[(5, 5)] = 0.0;
        assert!(matches!(
            min_detectable_wrench(&k, &[1.0; 6]),
            Err(WrenchError::Singular { .. })
        ));
    }
}
