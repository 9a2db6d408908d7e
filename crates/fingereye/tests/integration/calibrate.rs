//! `fingereye calibrate fit | simulate | sensitivity` end to end, and the simulated calibration
//! through the library: the fit must recover a known stiffness from rendered, sensed pairs.

use fingereye::calibration::sha256_hex;
use fingereye_sense::wrench::simulate::{self as calibsim, CalibSimConfig};
use fingereye_sense::wrench::{
    fit, read_pairs_csv, write_pairs_csv, Axis, CalibrationPair, FitOptions, WrenchModel,
};
use nalgebra::{Matrix6, Vector6};
use serde_json::Value;

use crate::cli::{run, scratch, stderr, stdout};

/// The last stdout line as JSON.
fn last_json(out: &str) -> Value {
    let line = out.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {out}"))
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("not an array: {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap_or(f64::NAN))
        .collect()
}

/// Exact single-axis pairs of a known model: loads on a grid, ΔL = K⁻¹(F − b).
fn exact_pairs(model: &WrenchModel, per_axis: usize) -> Vec<CalibrationPair> {
    let c = model.k.try_inverse().expect("invertible");
    let full = [0.15, 0.15, 0.4, 1e-3, 5e-4, 2.5e-2];
    let mut out = Vec::new();
    for a in Axis::ALL {
        for i in 0..per_axis {
            let mut f = Vector6::zeros();
            f[a.index()] = full[a.index()] * (2.0 * i as f64 / (per_axis - 1) as f64 - 1.0);
            let dl = c * (f - model.b);
            out.push(CalibrationPair {
                axis: a,
                deformation: dl.into(),
                wrench: f.into(),
                line: 0,
            });
        }
    }
    out
}

#[test]
fn sensitivity_reproduces_the_papers_resolution_without_a_model() {
    let o = run(&["calibrate", "sensitivity", "--static-frames", "0", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j = last_json(&stdout(&o));
    let dl = numbers(&j["delta_l_min"]);
    // The paper: ΔL_min = [0.0135 mm ×3, 0.0136 rad ×3].
    for (i, v) in dl.iter().enumerate() {
        let want = if i < 3 { "0.0135" } else { "0.0136" };
        assert_eq!(format!("{v:.4}"), want, "{i}: {v}");
    }
    assert!(
        j["f_min_analytic"].is_null() && j["f_min_empirical"].is_null(),
        "{j}"
    );
}

#[test]
fn sensitivity_propagates_through_a_model_analytic_and_empirical() {
    // The diagonal stiffness the paper's F_min / ΔL_min imply: propagating must give the paper's F_min.
    let dl_paper = [0.5e-3 / 37.0; 3];
    let theta = std::f64::consts::PI / 12.0;
    let dth = theta / (2.0 * 18.5 * (theta / 2.0).sin()) * 0.25;
    let f_paper = [4.30e-3, 4.22e-3, 9.93e-3, 0.32e-3, 0.13e-3, 8.55e-3];
    let k = Matrix6::from_diagonal(&Vector6::from_fn(|i, _| {
        f_paper[i] / if i < 3 { dl_paper[i] } else { dth }
    }));
    let dir = scratch("sensitivity-model");
    let model = dir.join("diag.toml");
    std::fs::write(
        &model,
        WrenchModel::linear(k, Vector6::zeros())
            .to_toml_string()
            .unwrap(),
    )
    .unwrap();
    let o = run(&[
        "calibrate",
        "sensitivity",
        "--model",
        model.to_str().unwrap(),
        "--static-frames",
        "12",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let j = last_json(&text);
    let fa = numbers(&j["f_min_analytic"]);
    for i in 0..6 {
        assert!(
            (fa[i] - f_paper[i]).abs() < 1e-9,
            "{i}: {} vs {}",
            fa[i],
            f_paper[i]
        );
    }
    // Our pipeline resolves far better than the paper's 0.25 px assumption, so the empirical F_min is
    // positive and below the analytic one on every axis.
    let fe = numbers(&j["f_min_empirical"]);
    assert!(
        fe.iter().zip(&fa).all(|(e, a)| *e > 0.0 && e < a),
        "{fe:?} vs {fa:?}"
    );
    assert_eq!(j["static_frames"].as_u64(), Some(12));
    assert!(text.contains("F_min empirical"), "{text}");
}

#[test]
fn fit_recovers_a_known_model_and_writes_model_and_plots() {
    let mut truth = calibsim::default_truth();
    truth.b = Vector6::new(2e-3, -1e-3, 5e-3, 1e-6, -2e-6, 3e-5);
    let dir = scratch("fit-exact");
    let csv = dir.join("pairs.csv");
    let mut buf = Vec::new();
    write_pairs_csv(&mut buf, &exact_pairs(&truth, 25)).unwrap();
    std::fs::write(&csv, &buf).unwrap();
    let out = dir.join("model").join("wrench.toml");
    let o = run(&[
        "calibrate",
        "fit",
        "--pairs",
        csv.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j = last_json(&stdout(&o));
    let k = j["k"].as_array().expect("k");
    assert_eq!(k.len(), 6);
    for r in 0..6 {
        let row = numbers(&k[r]);
        assert_eq!(row.len(), 6);
        for c in 0..6 {
            // The CSV keeps 11 significant digits, so the recovery is that exact.
            let tol = 1e-6 * truth.k.norm();
            assert!(
                (row[c] - truth.k[(r, c)]).abs() < tol,
                "K[{r}][{c}] {} vs {}",
                row[c],
                truth.k[(r, c)]
            );
        }
    }
    let b = numbers(&j["b"]);
    for i in 0..6 {
        assert!((b[i] - truth.b[i]).abs() < 1e-8, "b[{i}]");
    }
    assert!(numbers(&j["r2_test"]).iter().all(|&r| r > 0.999_999), "{j}");
    assert_eq!(numbers(&j["rmse"]).len(), 6);

    let model = WrenchModel::load(&out).expect("the written model loads");
    assert_eq!(
        model.metadata.source_sha256.as_deref(),
        Some(sha256_hex(&buf).as_str())
    );
    let fit = model.metadata.fit.as_ref().expect("fit settings");
    assert_eq!((fit.pairs, fit.pairs_test), (150, 30));
    assert_eq!(model.metadata.components.len(), 6);
    assert!(model
        .metadata
        .created_utc
        .as_deref()
        .is_some_and(|d| d.ends_with('Z')));
    for c in ["fx", "fy", "fz", "tx", "ty", "tz", "all"] {
        let png = dir.join("model").join(format!("wrench_{c}.png"));
        assert!(
            image::open(&png).is_ok(),
            "{} missing or unreadable",
            png.display()
        );
    }
}

#[test]
fn fit_reports_bad_rows_by_line_and_too_few_pairs_per_axis() {
    let dir = scratch("fit-bad");
    let header = "axis,dx_mm,dy_mm,dz_mm,rx_rad,ry_rad,rz_rad,fx_n,fy_n,fz_n,tx_nm,ty_nm,tz_nm\n";
    let bad = dir.join("bad.csv");
    std::fs::write(
        &bad,
        format!("{header}fx,0,0,0,0,0,0,1,0,0,0,0,0\nfx,0.1,zero,0,0,0,0,1,0,0,0,0,0\nfq,0,0,0,0,0,0,1,0,0,0,0,0\n"),
    )
    .unwrap();
    let out = dir.join("w.toml");
    let o = run(&[
        "calibrate",
        "fit",
        "--pairs",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("line 3: dy_mm = \"zero\" is not a number"),
        "{err}"
    );
    assert!(err.contains("line 4: axis \"fq\""), "{err}");
    assert!(!out.exists(), "no model may be written from a bad file");

    let few = dir.join("few.csv");
    let mut buf = Vec::new();
    write_pairs_csv(&mut buf, &exact_pairs(&calibsim::default_truth(), 6)).unwrap();
    std::fs::write(&few, &buf).unwrap();
    let o = run(&[
        "calibrate",
        "fit",
        "--pairs",
        few.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(
        err.contains("axis fx has 6 pair(s); at least 10 are needed per axis"),
        "{err}"
    );
}

#[test]
fn simulate_writes_sensed_pairs_and_the_truth_it_used() {
    let dir = scratch("simulate");
    let pairs = dir.join("pairs.csv");
    let truth = dir.join("truth.toml");
    let o = run(&[
        "calibrate",
        "simulate",
        "--pairs-per-axis",
        "10",
        "--out",
        pairs.to_str().unwrap(),
        "--truth-out",
        truth.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j = last_json(&stdout(&o));
    assert_eq!(j["frames"].as_u64(), Some(60));
    let read = read_pairs_csv(std::fs::File::open(&pairs).unwrap()).expect("pairs parse");
    assert_eq!(read.len() as u64, j["pairs"].as_u64().unwrap());
    assert!(read.len() >= 55, "only {} of 60 frames sensed", read.len());
    let t = WrenchModel::load(&truth).expect("truth loads");
    assert!((t.k - calibsim::default_truth().k).norm() < 1e-9 * t.k.norm());

    // A ground truth that is not positive definite is refused before anything is rendered.
    let mut bad = calibsim::default_truth();
    bad.k[(2, 2)] = -740.0;
    let bad_path = dir.join("bad.toml");
    std::fs::write(&bad_path, bad.to_toml_string().unwrap()).unwrap();
    let o = run(&[
        "calibrate",
        "simulate",
        "--truth",
        bad_path.to_str().unwrap(),
        "--out",
        pairs.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("not positive definite"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn simulated_pairs_recover_the_ground_truth_stiffness() {
    // Rendered and sensed: the same path as the demo's section 2 (which runs ≥ 1,000 pairs), on fewer
    // pairs and with the same acceptance bounds.
    let truth = calibsim::default_truth();
    let cfg = CalibSimConfig {
        pairs_per_axis: 40,
        seed: 3,
        ..CalibSimConfig::default()
    };
    let sim = calibsim::simulate(&truth, &cfg, |_, _| {}).expect("simulation runs");
    assert_eq!(sim.frames, 240);
    assert_eq!(sim.invalid_frames, 0);
    let err = sim.deformation_rms_error();
    assert!(
        err[..3].iter().all(|&e| e < 2e-6),
        "ΔL translation error {err:?}"
    );
    assert!(
        err[3..].iter().all(|&e| e < 2e-4),
        "ΔL rotation error {err:?}"
    );
    let cal = fit(&sim.calibration_pairs(), &FitOptions::default()).expect("fits");
    let r2 = cal.r2_test();
    assert!(r2[..3].iter().all(|&r| r >= 0.999), "{r2:?}");
    assert!(r2[3..].iter().all(|&r| r >= 0.99), "{r2:?}");
    let k_err = calibsim::relative_frobenius_error(&cal.model.k, &truth.k);
    assert!(k_err <= 0.02, "K error {k_err}");
    // The couplings are recovered too, not only the dominant diagonal: the shear–tilt terms within 5 %.
    for (r, c) in [(0, 4), (1, 3)] {
        let rel = (cal.model.k[(r, c)] / truth.k[(r, c)] - 1.0).abs();
        assert!(
            rel < 0.05,
            "K[{r}][{c}] {} vs {}",
            cal.model.k[(r, c)],
            truth.k[(r, c)]
        );
    }
}
