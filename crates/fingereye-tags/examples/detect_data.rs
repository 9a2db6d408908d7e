//! Runs the full-frame detector on a folder of PNGs with a `gt.json` and prints per-kind detection rates
//! (the scorer of [`fingereye_tags::truth`]). `cargo run --release -p fingereye-tags --example detect_data -- DIR`
//!
//! `NOLENS=1` detects without the camera model; `DUMP=FILE` writes that frame's binary image to /tmp/bin.png.

use std::{collections::BTreeMap, path::PathBuf, time::Instant};

use fingereye_camera::CameraModel;
use fingereye_tags::truth::{GroundTruth, ScoreByKind, MATCH_PX};
use fingereye_tags::{Detector, DetectorConfig, TagFamily};
use nalgebra::Vector2;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "../shared/data/tags".into()),
    );
    let gt = GroundTruth::load(&dir.join("gt.json"))?;
    let camera = CameraModel::load(&dir.join("camera.toml"))?;
    let mut det = Detector::new(TagFamily::tag25h9(), DetectorConfig::default())?;
    let mut scores = ScoreByKind::default();
    let mut times: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut out = Vec::new();
    for truth in &gt.frames {
        let img = image::open(dir.join(&truth.file))?.to_luma8();
        out.clear(); // `detect` appends
        let t0 = Instant::now();
        if std::env::var("NOLENS").is_ok() {
            det.detect(&img, None, &mut out)
        } else {
            det.detect(&img, Some(&camera), &mut out)
        };
        times
            .entry(truth.kind.clone())
            .or_default()
            .push(t0.elapsed().as_secs_f64() * 1e3);
        let detections: Vec<(u32, [Vector2<f64>; 4])> =
            out.iter().map(|d| (d.id, d.corners)).collect();
        scores.add(&gt.ids, truth, &detections);

        // Diagnostics: which visible tags were missed, and what the bad detections were.
        let matches = |k: usize, corners: &[Vector2<f64>; 4]| {
            corners
                .iter()
                .zip(&truth.corners[k])
                .all(|(c, t)| (c - t).norm() <= MATCH_PX)
        };
        let missed: Vec<u32> = (0..gt.ids.len())
            .filter(|&k| truth.visible[k])
            .filter(|&k| {
                !out.iter()
                    .any(|d| d.id == gt.ids[k] && matches(k, &d.corners))
            })
            .map(|k| gt.ids[k])
            .collect();
        for d in &out {
            let k = gt.ids.iter().position(|&i| i == d.id);
            if !k.is_some_and(|k| matches(k, &d.corners)) {
                eprintln!(
                    "{}: bad detection id {} {:?} truth {:?} ham {} rms {}",
                    truth.file,
                    d.id,
                    d.corners.map(|c| (c.x.round(), c.y.round())),
                    k.map(|k| truth.corners[k].map(|c| (c.x.round(), c.y.round()))),
                    d.hamming,
                    d.edge_rms_px
                );
            }
        }
        if std::env::var("DUMP").as_deref() == Ok(truth.file.as_str()) {
            det.binary_image(&img).save("/tmp/bin.png")?;
        }
        if !missed.is_empty() {
            eprintln!("{}: missed {missed:?} {:?}", truth.file, det.stats());
        }
    }
    for (kind, s) in &scores.kinds {
        let t = times.get_mut(kind).ok_or("a scored kind without times")?;
        t.sort_by(f64::total_cmp);
        println!(
            "{kind:6} det {:.4} ({}/{}) bad {} median {:.2} ms",
            s.rate(),
            s.found,
            s.visible,
            s.bad,
            t[t.len() / 2]
        );
    }
    Ok(())
}
