//! Runs the full-frame detector on a folder of PNGs with a `gt.json` and prints per-kind detection rates.
//! `cargo run --release -p fingereye-tags --example detect_data -- DIR`

use std::{collections::BTreeMap, path::PathBuf, time::Instant};

use fingereye_tags::{Detector, DetectorConfig, TagFamily};
use nalgebra::Vector2;

/// The data set's lens (fx = fy = 190, k1 = −0.15, k2 = 0.03), enough for this example.
struct Radial;
impl fingereye_tags::Lens for Radial {
    fn width(&self) -> u32 {
        640
    }
    fn height(&self) -> u32 {
        480
    }
    fn normalized_to_pixel(&self, x: Vector2<f64>) -> Vector2<f64> {
        let r2 = x.norm_squared();
        let k = 1.0 - 0.15 * r2 + 0.03 * r2 * r2;
        Vector2::new(190.0 * x.x * k + 319.5, 190.0 * x.y * k + 239.5)
    }
    fn pixel_to_normalized(&self, uv: Vector2<f64>) -> Option<Vector2<f64>> {
        let d = Vector2::new((uv.x - 319.5) / 190.0, (uv.y - 239.5) / 190.0);
        let rd = d.norm();
        let mut r = rd;
        for _ in 0..30 {
            let f = r * (1.0 - 0.15 * r * r + 0.03 * r.powi(4)) - rd;
            let df = 1.0 - 0.45 * r * r + 0.15 * r.powi(4);
            r -= f / df;
        }
        Some(if rd > 0.0 { d * (r / rd) } else { d })
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "../shared/data/tags".into()),
    );
    let gt: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("gt.json"))?)?;
    let mut det = Detector::new(TagFamily::tag25h9(), DetectorConfig::default())?;
    let mut acc: BTreeMap<String, (usize, usize, usize, Vec<f64>)> = BTreeMap::new();
    for f in gt["frames"].as_array().ok_or("frames")? {
        let file = f["file"].as_str().ok_or("file")?;
        let kind = f["kind"].as_str().unwrap_or("?").to_string();
        let img = image::open(dir.join(file))?.to_luma8();
        let mut out = Vec::new();
        let t0 = Instant::now();
        if std::env::var("NOLENS").is_ok() {
            det.detect(&img, None, &mut out)
        } else {
            det.detect(&img, Some(&Radial), &mut out)
        };
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let corners = f["corners"].as_array().ok_or("corners")?;
        let c = |id: usize, k: usize| {
            Vector2::new(
                corners[id][k][0].as_f64().unwrap_or(0.0),
                corners[id][k][1].as_f64().unwrap_or(0.0),
            )
        };
        let a = acc.entry(kind).or_default();
        a.3.push(ms);
        let mut missed = Vec::new();
        for id in 0..corners.len() {
            let visible = f["in_image"][id].as_bool().unwrap_or(false)
                && f["occluded_frac"][id].as_f64().unwrap_or(1.0) == 0.0;
            let good = out.iter().any(|d| {
                d.id as usize == id && (0..4).all(|k| (d.corners[k] - c(id, k)).norm() < 3.0)
            });
            if visible {
                a.0 += 1;
                if good {
                    a.1 += 1
                } else {
                    missed.push(id)
                }
            }
        }
        for d in &out {
            let id = d.id as usize;
            if id >= corners.len() || !(0..4).all(|k| (d.corners[k] - c(id, k)).norm() < 3.0) {
                a.2 += 1;
                eprintln!(
                    "{file}: bad detection id {id} {:?} truth {:?} ham {} rms {}",
                    d.corners.map(|c| (c.x.round(), c.y.round())),
                    (0..4)
                        .map(|k| (c(id, k).x.round(), c(id, k).y.round()))
                        .collect::<Vec<_>>(),
                    d.hamming,
                    d.edge_rms_px
                );
            }
        }
        if std::env::var("DUMP").as_deref() == Ok(file) {
            det.binary_image(&img).save("/tmp/bin.png")?;
        }
        if !missed.is_empty() {
            eprintln!("{file}: missed {missed:?} {:?}", det.stats());
        }
    }
    for (k, a) in acc.iter_mut() {
        a.3.sort_by(f64::total_cmp);
        println!(
            "{k:6} det {:.4} ({}/{}) bad {} median {:.2} ms",
            a.1 as f64 / a.0.max(1) as f64,
            a.1,
            a.0,
            a.2,
            a.3[a.3.len() / 2]
        );
    }
    Ok(())
}
