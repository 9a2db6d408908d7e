//! Corner accuracy of acquisition + tracking on plates rendered at known poses with our renderer.
//! `cargo run --release -p fingereye-sense --example score_render -- [blur_px] [noise_dn] [supersample]`

use fingereye_sense::{CameraModel, PlateSensor, SensorConfig};
use fingereye_tags::{
    render::{project_corners, render_plate, RenderOptions},
    BoardLayout, TagFamily,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let arg = |i: usize, d: f64| {
        std::env::args()
            .nth(i)
            .and_then(|s| s.parse().ok())
            .unwrap_or(d)
    };
    let (blur, noise, ss) = (arg(1, 0.8), arg(2, 1.5), arg(3, 4.0) as u32);
    let mut cam = CameraModel::load(std::path::Path::new("../shared/data/tags/camera.toml"))?;
    if std::env::var("NODIST").is_ok() {
        cam.distortion = [0.0; 5];
    }
    let flat = std::env::var("FLAT").is_ok();
    let layout = BoardLayout::load(std::path::Path::new("../shared/data/tags/layout.toml"))?;
    let fam = TagFamily::tag25h9();
    let mut cfg = SensorConfig::default();
    if std::env::var("NOBLUR").is_ok() {
        cfg.tracker.blur_correction = false;
    }
    let mut sensor = PlateSensor::new(cam.clone(), layout.clone(), fam.clone(), cfg)?;
    let (mut errs, mut radial, mut n_t) = (Vec::new(), 0.0, 0usize);
    for k in 0..10 {
        let s = if flat { 0.0 } else { k as f64 / 9.0 - 0.5 };
        let pose = Isometry3::from_parts(
            Translation3::new(0.8e-3 * s, -0.6e-3 * s, 10e-3 + 0.5e-3 * s),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.08 * s, -0.06 * s, 0.15 * s)),
        );
        let opts = RenderOptions {
            seed: k,
            blur_sigma_px: blur,
            read_noise_dn: noise,
            shot_noise: if noise > 0.0 { 0.5 } else { 0.0 },
            supersample: ss,
            ..RenderOptions::default()
        };
        let img = render_plate(&cam, &pose, &layout, &fam, &opts)?;
        let truth = project_corners(&cam, &pose, &layout);
        sensor.reset_tracking();
        let rep = sensor.process(&img)?.clone();
        let sig = sensor.blur_sigma_px();
        if k == 0 {
            println!("mode {:?} tags {} σ {sig:.3}", rep.mode, rep.tags.len());
        }
        n_t += rep.tags.len();
        for t in &rep.tags {
            let Some((_, c, _)) = truth.iter().find(|x| x.0 == t.id) else {
                continue;
            };
            let centre = c.iter().sum::<Vector2<f64>>() / 4.0;
            for i in 0..4 {
                let e = t.corners[i] - c[i];
                errs.push(e.norm());
                if std::env::var("WORST").is_ok() && e.norm() > 0.0 && k == 0 {
                    println!(
                        "frame {k} tag {} corner {i} err ({:.3},{:.3}) at ({:.1},{:.1})",
                        t.id, e.x, e.y, c[i].x, c[i].y
                    );
                }
                radial += e.dot(&(c[i] - centre).normalize());
            }
        }
    }
    let n = errs.len() as f64;
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    errs.sort_by(f64::total_cmp);
    println!("blur {blur} noise {noise} ss {ss}: tags {n_t} corner RMS {rms:.4} med {:.4} p95 {:.4} radial bias {:.4} σ_est {:.3}", errs[errs.len() / 2], errs[errs.len() * 95 / 100], radial / n, 0.0);
    Ok(())
}
