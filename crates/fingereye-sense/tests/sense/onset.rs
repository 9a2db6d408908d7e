//! Contact onset on synthetic press-depth traces whose noise is the pipeline's own measured jitter.
//!
//! The jitter σ of the press depth is measured here by rendering a static plate (blur 0.8 px, read
//! noise 1.5 DN, fresh noise each frame), tracking it through a tared `PlateSensor`, and taking the
//! standard deviation of −δz. The traces then press linearly or Hertz-like (depth ∝ t^1.5) through each
//! preset threshold at a known fractional frame time, with that σ as Gaussian noise.

#![allow(clippy::unwrap_used)] // test helpers fail loudly on unexpected errors

use fingereye_sense::{CameraModel, OnsetConfig, OnsetDetector, OnsetPresets, PlateSensor};
use fingereye_sense::{SensorConfig, TareReference};
use fingereye_tags::{
    render::{render_plate, RenderOptions},
    BoardLayout, TagFamily,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const DT_S: f64 = 0.02;
const DT_NS: u64 = 20_000_000;
/// Plate deflection rate of the synthetic presses at the crossing, m/s: 0.5 mm/s, 10 µm per frame,
/// the order of the thinnest thresholds per frame (a press through a 0.01–0.1 mm threshold within a
/// few frames of a 3–150-frame approach).
const PRESS_RATE_MPS: f64 = 0.5e-3;

/// σ of the press depth over static rendered frames with the given camera noise, and the mean 1σ of the
/// pose's z translation that the PnP's covariance gives for those frames, metres.
fn measured_jitter_m(read_noise_dn: f64, shot_noise: f64) -> (f64, f64) {
    let cam = CameraModel::simulated_tip();
    let layout = BoardLayout::fingereye_default();
    let family = TagFamily::tag25h9();
    let mut sensor = PlateSensor::new(
        cam.clone(),
        layout.clone(),
        family.clone(),
        SensorConfig::default(),
    )
    .unwrap();
    let pose = Isometry3::from_parts(
        Translation3::new(0.1e-3, -0.1e-3, 10e-3),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.02, -0.01, 0.03)),
    );
    let opts = |seed| RenderOptions {
        blur_sigma_px: 0.8,
        read_noise_dn,
        shot_noise,
        seed,
        ..RenderOptions::default()
    };
    let frame = |sensor: &mut PlateSensor, seed| {
        let img = render_plate(&cam, &pose, &layout, &family, &opts(seed)).unwrap();
        let rep = sensor.process(&img).unwrap();
        assert!(rep.valid, "static frame {seed}: {:?}", rep.invalid_reason);
        let pose = rep.pose.as_ref().unwrap();
        (
            pose.camera_from_plate,
            rep.deformation,
            pose.covariance[(5, 5)].sqrt(),
        )
    };
    let tare: Vec<_> = (0..8).map(|s| frame(&mut sensor, 1000 + s).0).collect();
    sensor.set_reference(TareReference::from_poses(&tare).unwrap());
    let mut predicted = 0.0;
    let depths: Vec<f64> = (0..40)
        .map(|s| {
            let (_, deformation, sigma_z) = frame(&mut sensor, 2000 + s);
            predicted += sigma_z;
            deformation.unwrap().press_depth()
        })
        .collect();
    let n = depths.len() as f64;
    let mean = depths.iter().sum::<f64>() / n;
    let sigma = (depths.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    (sigma, predicted / n)
}

/// Depth of a press starting at `t0_s` with rate `PRESS_RATE_MPS` at the crossing of `thr`.
fn press(shape: u8, t_s: f64, t0_s: f64, thr: f64) -> f64 {
    let s = (t_s - t0_s).max(0.0);
    match shape {
        0 => PRESS_RATE_MPS * s,
        // d = a·s^1.5 with slope 1.5·a·s_c^0.5 = rate at the crossing d(s_c) = thr, so
        // s_c = 1.5·thr/rate and a = thr / s_c^1.5.
        _ => {
            let s_c = 1.5 * thr / PRESS_RATE_MPS;
            thr * (s / s_c).powf(1.5)
        }
    }
}

#[test]
fn press_depth_jitter_is_the_image_noise_propagated_and_bounded_by_the_pose_covariance() {
    // Known answers of first-order error propagation: no image noise, no jitter at all (the
    // pipeline is deterministic); the jitter is linear in the corner noise, so doubling the read
    // noise (shot noise off) doubles it. With 40 frames each sample σ is within about ±22 % of its
    // true value at 95 %, so the ratio lies in [1.5, 2.7] unless the pipeline filters the noise or adds
    // a floor of its own.
    let (quiet, quiet_cov) = measured_jitter_m(0.0, 0.0);
    assert!(quiet < 1e-12, "identical frames jitter by {quiet:e} m");
    eprintln!(
        "without noise the pose covariance still gives {:.3} µm (the static model error)",
        quiet_cov * 1e6
    );
    let (one, _) = measured_jitter_m(1.5, 0.0);
    let (two, _) = measured_jitter_m(3.0, 0.0);
    let ratio = two / one;
    eprintln!(
        "σ at read noise 1.5 DN: {:.3} µm, at 3.0 DN: {:.3} µm (ratio {ratio:.2})",
        one * 1e6,
        two * 1e6
    );
    assert!(
        (1.5..2.7).contains(&ratio),
        "σ(3 DN)/σ(1.5 DN) = {ratio:.3}"
    );
    // The covariance σ²(JᵀJ)⁻¹ takes σ² from each frame's residuals, which hold the static model
    // error (blur bias, print) besides the noise: it bounds the frame-to-frame spread from above
    // (here it is about 2.5× the spread), up to the sample σ's +22 %.
    let (sigma, predicted) = measured_jitter_m(1.5, 0.5);
    assert!(
        sigma < 1.3 * predicted,
        "σ = {sigma:e} m exceeds the pose covariance's {predicted:e} m"
    );
}

#[test]
fn onset_is_within_one_frame_at_the_measured_jitter_and_never_false() {
    let (sigma, _) = measured_jitter_m(1.5, 0.5);
    eprintln!("measured press-depth jitter σ = {:.3} µm", sigma * 1e6);
    assert!(
        sigma > 0.0,
        "a static plate with image noise must jitter: σ = {sigma:e} m"
    );
    // Below about 5σ per frame, one-frame accuracy is a property of the noise, not of the detector.
    assert!(
        PRESS_RATE_MPS * DT_S > 5.0 * sigma,
        "measured σ = {sigma:e} m"
    );
    let noise = Normal::new(0.0, sigma).unwrap();
    let presets = OnsetPresets::builtin();
    let mut checked = 0;
    for preset in &presets.objects {
        let thr = preset.onset_config().threshold_m;
        for debounce in [1, 3] {
            for seed in 0..6u64 {
                for shape in [0u8, 1] {
                    let mut rng = ChaCha8Rng::seed_from_u64(seed * 31 + u64::from(shape));
                    // The press starts at a seed-dependent fractional frame time.
                    let t0 = (20.0 + 0.37 * seed as f64 + 0.11 * f64::from(shape)) * DT_S;
                    let t_cross = match shape {
                        0 => t0 + thr / PRESS_RATE_MPS,
                        _ => t0 + 1.5 * thr / PRESS_RATE_MPS,
                    };
                    // First frame whose true depth is above the threshold.
                    let true_frame = (t_cross / DT_S).floor() as u64 + 1;
                    let cfg = OnsetConfig {
                        debounce_frames: debounce,
                        ..OnsetConfig::new(thr)
                    };
                    let mut det = OnsetDetector::new(cfg).unwrap();
                    let mut found = None;
                    for i in 0..true_frame + 20 {
                        let t = i as f64 * DT_S;
                        let d = press(shape, t, t0, thr) + noise.sample(&mut rng);
                        if let Some(ev) = det.update(i * DT_NS, Some(d)) {
                            found = Some((i, ev));
                            break;
                        }
                    }
                    let ctx = format!(
                        "{} thr {thr:e} m, debounce {debounce}, seed {seed}, shape {shape}, \
                         σ {sigma:e} m, true frame {true_frame}",
                        preset.name
                    );
                    let Some((at, fingereye_sense::OnsetEvent::Contact(o))) = found else {
                        panic!("{ctx}: no onset ({found:?})")
                    };
                    assert!(o.frame.abs_diff(true_frame) <= 1, "{ctx}: onset {o:?}");
                    assert!(
                        o.timestamp_ns.abs_diff(true_frame * DT_NS) <= DT_NS,
                        "{ctx}: {o:?}"
                    );
                    assert_eq!(o.detected_frame, o.frame + u64::from(debounce) - 1, "{ctx}");
                    assert_eq!(at, o.detected_frame, "{ctx}");
                    checked += 1;
                }
            }
        }
    }
    assert_eq!(checked, 9 * 2 * 6 * 2);

    // 10,000 no-contact frames at the smallest preset threshold: never a contact.
    let min_thr = presets
        .objects
        .iter()
        .map(|p| p.onset_config().threshold_m)
        .fold(f64::INFINITY, f64::min);
    assert_eq!(min_thr, 0.01e-3);
    for seed in [7u64, 8] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut det = OnsetDetector::new(OnsetConfig::new(min_thr)).unwrap();
        for i in 0..10_000u64 {
            let d = noise.sample(&mut rng);
            assert_eq!(
                det.update(i * DT_NS, Some(d)),
                None,
                "frame {i}, seed {seed}, σ {sigma:e} m"
            );
        }
    }
}
