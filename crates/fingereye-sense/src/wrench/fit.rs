//! Least-squares calibration of a [`WrenchModel`] from single-axis loading pairs, with the paper's
//! per-axis 80 % / 20 % fit/test split.

use nalgebra::{DMatrix, Matrix6, SMatrix, Vector6};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::model::{quadratic_features, ComponentStats, FitSettings, WrenchModel, QUADRATIC_TERMS};
use super::{Axis, CalibrationPair, WrenchError};

/// Singular values below this fraction of the largest count as zero when judging the rank.
const RANK_TOL: f64 = 1e-10;

/// How to fit.
#[derive(Clone, Debug, PartialEq)]
pub struct FitOptions {
    /// Fraction of each axis's pairs held out for testing (default: 0.2).
    pub test_fraction: f64,
    /// Seed of the split (default: 0); the same seed and pairs give the same split.
    pub seed: u64,
    /// Ridge penalty λ on standardised features, per fitting pair: minimises
    /// Σ‖F − g(ΔL)‖² + λ·n·Σ w² over the standardised coefficients w (default: 0).
    pub ridge: f64,
    /// Also fit the 21 quadratic terms (default: false).
    pub quadratic: bool,
    /// Fewest pairs per axis (default: 10, so 2 are held out at the default fraction).
    pub min_pairs_per_axis: usize,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            test_fraction: 0.2,
            seed: 0,
            ridge: 0.0,
            quadratic: false,
            min_pairs_per_axis: 10,
        }
    }
}

/// A held-out pair with its prediction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeldOutPair {
    /// Index into the fitted pairs.
    pub index: usize,
    /// The pair's loading axis.
    pub axis: Axis,
    /// The measured wrench, N and N·m.
    pub measured: [f64; 6],
    /// The model's wrench, N and N·m.
    pub predicted: [f64; 6],
}

/// A fitted model with its held-out evidence.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// The model; its metadata carries the fit settings and per-component statistics.
    pub model: WrenchModel,
    /// Every held-out pair and its prediction.
    pub held_out: Vec<HeldOutPair>,
    /// Per component fx … τz.
    pub stats: [ComponentStats; 6],
}

impl Calibration {
    /// R² on the held-out pairs, fx … τz.
    pub fn r2_test(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.stats[i].r2_test)
    }

    /// RMS error on the held-out pairs, fx … τz (N, N·m).
    pub fn rmse_test(&self) -> [f64; 6] {
        std::array::from_fn(|i| self.stats[i].rmse_test)
    }
}

impl FitOptions {
    fn validate(&self) -> Result<(), WrenchError> {
        if !(self.test_fraction > 0.0 && self.test_fraction < 1.0) {
            return Err(WrenchError::Option {
                field: "test_fraction",
                value: self.test_fraction.to_string(),
                rule: "must be in (0, 1)",
            });
        }
        if !(self.ridge >= 0.0 && self.ridge.is_finite()) {
            return Err(WrenchError::Option {
                field: "ridge",
                value: self.ridge.to_string(),
                rule: "must be finite and ≥ 0",
            });
        }
        if self.min_pairs_per_axis < 2 {
            return Err(WrenchError::Option {
                field: "min_pairs_per_axis",
                value: self.min_pairs_per_axis.to_string(),
                rule: "must be ≥ 2 (one to fit, one to hold out)",
            });
        }
        Ok(())
    }

    /// Held-out pairs of an axis with `n` pairs: the fraction rounded, at least one, leaving one to fit.
    fn test_count(&self, n: usize) -> usize {
        ((n as f64 * self.test_fraction).round() as usize).clamp(1, n.saturating_sub(1).max(1))
    }
}

/// Splits each axis's pairs into fit and test sets (seeded shuffle per axis, in axis order).
fn split(
    pairs: &[CalibrationPair],
    opts: &FitOptions,
) -> Result<(Vec<usize>, Vec<usize>), WrenchError> {
    let mut by_axis: [Vec<usize>; 6] = Default::default();
    for (i, p) in pairs.iter().enumerate() {
        by_axis[p.axis.index()].push(i);
    }
    let missing: Vec<Axis> = Axis::ALL
        .into_iter()
        .filter(|a| by_axis[a.index()].is_empty())
        .collect();
    if !missing.is_empty() {
        return Err(WrenchError::MissingAxes { missing });
    }
    let needed = opts.min_pairs_per_axis;
    let needed_test = opts.test_count(needed);
    for a in Axis::ALL {
        let rows = by_axis[a.index()].len();
        if rows < needed {
            return Err(WrenchError::TooFewRows {
                axis: a,
                rows,
                needed,
                needed_fit: needed - needed_test,
                needed_test,
                test_fraction: opts.test_fraction,
            });
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let (mut fit, mut test) = (Vec::new(), Vec::new());
    for idx in &mut by_axis {
        idx.shuffle(&mut rng);
        let n_test = opts.test_count(idx.len());
        test.extend_from_slice(&idx[..n_test]);
        fit.extend_from_slice(&idx[n_test..]);
    }
    fit.sort_unstable();
    test.sort_unstable();
    Ok((fit, test))
}

/// The feature vector of a pair: ΔL, then the quadratic products when asked for.
fn features(dl: &[f64; 6], quadratic: bool, out: &mut [f64]) {
    out[..6].copy_from_slice(dl);
    if quadratic {
        out[6..6 + QUADRATIC_TERMS].copy_from_slice(&quadratic_features(dl));
    }
}

/// Fits F = K·ΔL + b (+ Q·φ(ΔL)) by least squares over the fit split and scores it on the held-out
/// split. The design is standardised (centred, unit variance per feature) and solved by SVD, so a
/// rank-deficient design is an error unless a ridge term is given.
pub fn fit(pairs: &[CalibrationPair], opts: &FitOptions) -> Result<Calibration, WrenchError> {
    opts.validate()?;
    let (fit_idx, test_idx) = split(pairs, opts)?;
    let p = if opts.quadratic {
        6 + QUADRATIC_TERMS
    } else {
        6
    };
    let n = fit_idx.len();
    if n <= p {
        return Err(WrenchError::RankDeficient {
            rank: n.saturating_sub(1),
            params: p + 1,
            hint: format!(" (only {n} fitting pairs)"),
        });
    }

    let mut x = DMatrix::<f64>::zeros(n, p);
    let mut y = DMatrix::<f64>::zeros(n, 6);
    let mut row = vec![0.0; p];
    for (r, &i) in fit_idx.iter().enumerate() {
        features(&pairs[i].deformation, opts.quadratic, &mut row);
        for c in 0..p {
            x[(r, c)] = row[c];
        }
        for c in 0..6 {
            y[(r, c)] = pairs[i].wrench[c];
        }
    }
    let x_mean: Vec<f64> = (0..p).map(|c| x.column(c).mean()).collect();
    let x_std: Vec<f64> = (0..p)
        .map(|c| {
            let m = x_mean[c];
            (x.column(c).iter().map(|v| (v - m).powi(2)).sum::<f64>() / n as f64).sqrt()
        })
        .collect();
    let y_mean: Vec<f64> = (0..6).map(|c| y.column(c).mean()).collect();
    if let Some(c) = (0..p).find(|&c| !(x_std[c] > 0.0)) {
        return Err(WrenchError::RankDeficient {
            rank: p - 1,
            params: p + 1,
            hint: format!(
                " (feature {} is constant over the fitting pairs)",
                feature_name(c)
            ),
        });
    }
    for r in 0..n {
        for c in 0..p {
            x[(r, c)] = (x[(r, c)] - x_mean[c]) / x_std[c];
        }
        for c in 0..6 {
            y[(r, c)] -= y_mean[c];
        }
    }

    let svd = x.svd(true, true);
    let (Some(u), Some(v_t)) = (&svd.u, &svd.v_t) else {
        return Err(WrenchError::RankDeficient {
            rank: 0,
            params: p + 1,
            hint: " (SVD did not converge)".into(),
        });
    };
    let s_max = svd.singular_values.max();
    let rank = svd
        .singular_values
        .iter()
        .filter(|&&s| s > RANK_TOL * s_max)
        .count();
    if rank < p && opts.ridge == 0.0 {
        return Err(WrenchError::RankDeficient {
            rank: rank + 1,
            params: p + 1,
            hint: String::new(),
        });
    }
    // w = V·diag(s / (s² + λn))·Uᵀ·y: ridge in closed form; λ = 0 is the pseudo-inverse.
    let lambda_n = opts.ridge * n as f64;
    let uty = u.transpose() * &y;
    let mut scaled = uty;
    for (k, &s) in svd.singular_values.iter().enumerate() {
        let g = if s > RANK_TOL * s_max {
            s / (s * s + lambda_n)
        } else {
            0.0
        };
        scaled.row_mut(k).scale_mut(g);
    }
    let w = v_t.transpose() * scaled; // p × 6, standardised coefficients

    let mut k = Matrix6::zeros();
    let mut q = SMatrix::<f64, 6, QUADRATIC_TERMS>::zeros();
    let mut b = Vector6::from_column_slice(&y_mean);
    for c in 0..p {
        for out in 0..6 {
            let beta = w[(c, out)] / x_std[c];
            b[out] -= beta * x_mean[c];
            if c < 6 {
                k[(out, c)] = beta;
            } else {
                q[(out, c - 6)] = beta;
            }
        }
    }
    let mut model = WrenchModel::linear(k, b);
    if opts.quadratic {
        model.q = Some(q);
    }
    model.validate()?;

    let predict_all = |idx: &[usize]| -> Vec<[f64; 6]> {
        idx.iter()
            .map(|&i| model.predict(&pairs[i].deformation))
            .collect()
    };
    let fit_pred = predict_all(&fit_idx);
    let test_pred = predict_all(&test_idx);
    let stats: [ComponentStats; 6] = std::array::from_fn(|c| {
        let (r2_fit, rmse_fit) = score(pairs, &fit_idx, &fit_pred, c);
        let (r2_test, rmse_test) = score(pairs, &test_idx, &test_pred, c);
        ComponentStats {
            name: Axis::ALL[c].name().into(),
            unit: if c < 3 { "N".into() } else { "N*m".into() },
            r2_test,
            rmse_test,
            r2_fit,
            rmse_fit,
        }
    });
    model.metadata.components = stats.to_vec();
    model.metadata.fit = Some(FitSettings {
        pairs: pairs.len(),
        pairs_fit: fit_idx.len(),
        pairs_test: test_idx.len(),
        test_fraction: opts.test_fraction,
        seed: opts.seed,
        ridge: opts.ridge,
        quadratic: opts.quadratic,
    });
    let held_out = test_idx
        .iter()
        .zip(&test_pred)
        .map(|(&i, pred)| HeldOutPair {
            index: i,
            axis: pairs[i].axis,
            measured: pairs[i].wrench,
            predicted: *pred,
        })
        .collect();
    Ok(Calibration {
        model,
        held_out,
        stats,
    })
}

/// R² and RMSE of component `c` over the pairs `idx` with predictions `pred`. R² is NaN when the
/// component does not vary over the set (no variance to explain).
fn score(pairs: &[CalibrationPair], idx: &[usize], pred: &[[f64; 6]], c: usize) -> (f64, f64) {
    let n = idx.len() as f64;
    let mean = idx.iter().map(|&i| pairs[i].wrench[c]).sum::<f64>() / n;
    let (mut ss_res, mut ss_tot) = (0.0, 0.0);
    for (&i, p) in idx.iter().zip(pred) {
        let m = pairs[i].wrench[c];
        ss_res += (m - p[c]).powi(2);
        ss_tot += (m - mean).powi(2);
    }
    let r2 = if ss_tot > 0.0 {
        1.0 - ss_res / ss_tot
    } else {
        f64::NAN
    };
    (r2, (ss_res / n).sqrt())
}

/// Name of feature `c` for error messages.
fn feature_name(c: usize) -> String {
    const N: [&str; 6] = ["dx", "dy", "dz", "rx", "ry", "rz"];
    if c < 6 {
        return N[c].into();
    }
    let mut m = 6;
    for i in 0..6 {
        for j in i..6 {
            if m == c {
                return format!("{}·{}", N[i], N[j]);
            }
            m += 1;
        }
    }
    format!("#{c}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;
    use rand_distr::{Distribution, Normal};

    /// A coupled SPD stiffness of the paper's size.
    fn truth() -> Matrix6<f64> {
        let d = Vector6::<f64>::new(320.0, 310.0, 740.0, 0.025, 0.012, 0.6);
        let mut c = Matrix6::<f64>::identity();
        for (i, j, v) in [(0, 4, 0.3), (1, 3, -0.3), (0, 1, 0.1), (3, 4, 0.1)] {
            c[(i, j)] = v;
            c[(j, i)] = v;
        }
        Matrix6::from_fn(|i, j| c[(i, j)] * (d[i] * d[j]).sqrt())
    }

    /// Single-axis loads F (others zero), ΔL = K⁻¹(F − b), with optional Gaussian noise on ΔL.
    fn synthetic(
        k: &Matrix6<f64>,
        b: &Vector6<f64>,
        per_axis: usize,
        noise: f64,
        seed: u64,
    ) -> Vec<CalibrationPair> {
        let c = k.try_inverse().unwrap();
        let full = [0.2, 0.2, 0.5, 1e-3, 6e-4, 3e-2];
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let normal = Normal::new(0.0, 1.0).unwrap();
        let mut out = Vec::new();
        for a in Axis::ALL {
            for _ in 0..per_axis {
                let mut f = Vector6::zeros();
                f[a.index()] = full[a.index()] * rng.random_range(-1.0..1.0);
                let dl = c * (f - b);
                let mut d = [0.0; 6];
                for i in 0..6 {
                    let scale = if i < 3 { 1e-3 } else { 1e-2 };
                    d[i] = dl[i] + noise * scale * normal.sample(&mut rng);
                }
                out.push(CalibrationPair {
                    axis: a,
                    deformation: d,
                    wrench: [f[0], f[1], f[2], f[3], f[4], f[5]],
                    line: 0,
                });
            }
        }
        out
    }

    #[test]
    fn exact_pairs_recover_k_and_b() {
        let k = truth();
        let b = Vector6::new(0.003, -0.001, 0.002, 1e-5, 0.0, -2e-4);
        let pairs = synthetic(&k, &b, 40, 0.0, 3);
        let cal = fit(&pairs, &FitOptions::default()).unwrap();
        assert!((cal.model.k - k).norm() / k.norm() < 1e-9);
        assert!((cal.model.b - b).norm() < 1e-9);
        for s in &cal.stats {
            assert!(s.r2_test > 1.0 - 1e-12, "{s:?}");
        }
        // Every axis holds out round(0.2·40) = 8 pairs.
        assert_eq!(cal.held_out.len(), 48);
        for a in Axis::ALL {
            assert_eq!(cal.held_out.iter().filter(|h| h.axis == a).count(), 8);
        }
    }

    #[test]
    fn quadratic_term_is_recovered_and_linear_fit_misses_it() {
        let k = truth();
        let mut q = SMatrix::<f64, 6, QUADRATIC_TERMS>::zeros();
        // Stiffening in z: fz += 4e5·δz² (N/m²), i.e. 0.1 N extra at 0.5 mm.
        q[(2, 11)] = 4e5; // δz·δz is quadratic feature 11 (after 6 products of δx and 5 of δy)
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut pairs = Vec::new();
        for a in Axis::ALL {
            for _ in 0..60 {
                let mut dl = [0.0; 6];
                for (i, v) in dl.iter_mut().enumerate() {
                    let s = if i < 3 { 5e-4 } else { 0.05 };
                    *v = s * rng.random_range(-1.0..1.0);
                }
                let f = k * Vector6::from_column_slice(&dl)
                    + q * SMatrix::<f64, QUADRATIC_TERMS, 1>::from_column_slice(
                        &quadratic_features(&dl),
                    );
                pairs.push(CalibrationPair {
                    axis: a,
                    deformation: dl,
                    wrench: [f[0], f[1], f[2], f[3], f[4], f[5]],
                    line: 0,
                });
            }
        }
        let quad = fit(
            &pairs,
            &FitOptions {
                quadratic: true,
                ..FitOptions::default()
            },
        )
        .unwrap();
        let qf = quad.model.q.unwrap();
        assert!((qf[(2, 11)] - 4e5).abs() < 1e-3 * 4e5, "{}", qf[(2, 11)]);
        assert!((quad.model.k - k).norm() / k.norm() < 1e-9);
        let lin = fit(&pairs, &FitOptions::default()).unwrap();
        assert!(lin.stats[2].rmse_test > 100.0 * quad.stats[2].rmse_test.max(1e-12));
        assert_eq!(feature_name(6 + 11), "dz·dz");
    }

    #[test]
    fn split_is_seeded_and_reproducible() {
        let pairs = synthetic(&truth(), &Vector6::zeros(), 20, 1e-3, 1);
        let a = fit(
            &pairs,
            &FitOptions {
                seed: 5,
                ..FitOptions::default()
            },
        )
        .unwrap();
        let b = fit(
            &pairs,
            &FitOptions {
                seed: 5,
                ..FitOptions::default()
            },
        )
        .unwrap();
        let c = fit(
            &pairs,
            &FitOptions {
                seed: 6,
                ..FitOptions::default()
            },
        )
        .unwrap();
        let idx = |cal: &Calibration| cal.held_out.iter().map(|h| h.index).collect::<Vec<_>>();
        assert_eq!(idx(&a), idx(&b));
        assert_ne!(idx(&a), idx(&c));
        assert_eq!(a.model, b.model);
    }

    #[test]
    fn too_few_and_missing_axes_are_errors_that_say_what_is_needed() {
        let mut pairs = synthetic(&truth(), &Vector6::zeros(), 12, 0.0, 2);
        pairs.retain(|p| p.axis != Axis::Ty || p.wrench[4] > 0.0);
        let n_ty = pairs.iter().filter(|p| p.axis == Axis::Ty).count();
        assert!(n_ty < 10);
        let err = fit(&pairs, &FitOptions::default()).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains(&format!("axis ty has {n_ty} pair(s)")),
            "{msg}"
        );
        assert!(msg.contains("at least 10"), "{msg}");
        pairs.retain(|p| p.axis != Axis::Ty && p.axis != Axis::Fx);
        let msg = fit(&pairs, &FitOptions::default()).unwrap_err().to_string();
        assert!(msg.contains("fx, ty"), "{msg}");
    }

    #[test]
    fn ridge_handles_a_rank_deficient_design_and_ols_refuses_it() {
        // Every pair has δθz = 0.3·δθx exactly: the two columns are collinear. The wrenches are
        // recomputed from the altered deformations, so the truth still fits every pair exactly.
        let k_true = truth();
        let mut pairs = synthetic(&k_true, &Vector6::zeros(), 20, 0.0, 4);
        for p in &mut pairs {
            p.deformation[5] = 0.3 * p.deformation[3];
            let f = k_true * Vector6::from_column_slice(&p.deformation);
            p.wrench = [f[0], f[1], f[2], f[3], f[4], f[5]];
        }
        let err = fit(&pairs, &FitOptions::default()).unwrap_err();
        assert!(
            matches!(
                err,
                WrenchError::RankDeficient {
                    rank: 6,
                    params: 7,
                    ..
                }
            ),
            "{err}"
        );
        let cal = fit(
            &pairs,
            &FitOptions {
                ridge: 1e-6,
                ..FitOptions::default()
            },
        )
        .unwrap();
        // The known answer. The data fix only K₃ + 0.3·K₅ (columns δθx, δθz); the other columns are
        // the truth. Standardised, the two columns are the same vector, so the minimum-norm solution
        // the vanishing ridge tends to gives them equal standardised weights: K₃·σ₃ = K₅·σ₅ with
        // σ₅ = 0.3·σ₃, i.e. K₅ = K₃ / 0.3. A ridge of 1e-6 shrinks by about 1e-6; the margin is 1e-4.
        let k = cal.model.k;
        let rel = |a: Vector6<f64>, b: Vector6<f64>| (a - b).norm() / b.norm();
        for c in [0, 1, 2, 4] {
            let err = rel(k.column(c).into_owned(), k_true.column(c).into_owned());
            assert!(err < 1e-4, "column {c}: relative error {err:e}");
        }
        let combined = k.column(3) + 0.3 * k.column(5);
        let combined_true = k_true.column(3) + 0.3 * k_true.column(5);
        let err = rel(combined, combined_true);
        assert!(err < 1e-4, "K₃ + 0.3·K₅: relative error {err:e}");
        let split = rel(k.column(5).into_owned(), k.column(3) / 0.3);
        assert!(split < 1e-4, "minimum-norm split K₅ = K₃/0.3: {split:e}");
        assert!(cal.model.b.norm() < 1e-6, "b = {:?}", cal.model.b);
    }

    #[test]
    fn bad_options_are_rejected() {
        let pairs = synthetic(&truth(), &Vector6::zeros(), 12, 0.0, 2);
        for opts in [
            FitOptions {
                test_fraction: 1.0,
                ..FitOptions::default()
            },
            FitOptions {
                ridge: -1.0,
                ..FitOptions::default()
            },
            FitOptions {
                ridge: f64::NAN,
                ..FitOptions::default()
            },
        ] {
            assert!(matches!(
                fit(&pairs, &opts),
                Err(WrenchError::Option { .. })
            ));
        }
    }
}
