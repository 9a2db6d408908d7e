//! Scores the pipeline on a rendered data set with ground truth (`gt.json`): detection rate, corner
//! error and pose error per frame kind. `cargo run --release -p fingereye-sense --example score_data -- DIR [track]`
//!
//! With `track`, each frame is processed twice and the second (tracking) pass is scored.

use std::{collections::BTreeMap, path::PathBuf};

use fingereye_sense::{CameraModel, PlateSensor, SensorConfig};
use fingereye_tags::truth::{pose_error, GroundTruth, MATCH_PX};
use fingereye_tags::{BoardLayout, TagFamily};
use nalgebra::Vector2;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = PathBuf::from(
        std::env::args()
            .nth(1)
            .unwrap_or_else(|| "../shared/data/tags".into()),
    );
    let track = std::env::args().nth(2).as_deref() == Some("track");
    let camera = CameraModel::load(&dir.join("camera.toml"))?;
    let layout = BoardLayout::load(&dir.join("layout.toml"))?;
    let gt = GroundTruth::load(&dir.join("gt.json"))?;
    let mut cfg = SensorConfig::default();
    if std::env::var("NOBLUR").is_ok() {
        cfg.tracker.blur_correction = false;
    }
    let mut sensor = PlateSensor::new(camera, layout, TagFamily::tag25h9(), cfg)?;
    #[derive(Default)]
    struct Acc {
        vis: usize,
        found: usize,
        bad: usize,
        se: f64,
        n: usize,
        bias: Vector2<f64>,
        terr: Vec<f64>,
        rerr: Vec<f64>,
        t: Vec<f64>,
        radial: f64,
        errs: Vec<f64>,
    }
    let mut acc: BTreeMap<String, Acc> = BTreeMap::new();
    for truth in &gt.frames {
        let file = truth.file.as_str();
        let img = image::open(dir.join(file))?.to_luma8();
        sensor.reset_tracking();
        let mut rep = sensor.process(&img)?.clone();
        if track {
            rep = sensor.process(&img)?.clone();
        }
        let a = acc.entry(truth.kind.clone()).or_default();
        a.t.push(rep.elapsed.as_secs_f64() * 1e3);
        let c = |k: usize, corner: usize| truth.corners[k][corner];
        let within = |corners: &[Vector2<f64>; 4], k: usize| {
            (0..4).all(|i| (corners[i] - c(k, i)).norm() <= MATCH_PX)
        };
        for (k, &id) in gt.ids.iter().enumerate() {
            let visible = truth.visible[k];
            let rep_t = rep
                .tags
                .iter()
                .find(|t| t.id == id && (t.used || !rep.valid));
            if let Some(t) = rep_t {
                let ok = within(&t.corners, k);
                if !ok {
                    a.bad += 1;
                }
                if ok && visible {
                    let centre = (0..4).map(|i| c(k, i)).sum::<Vector2<f64>>() / 4.0;
                    for i in 0..4 {
                        let e = t.corners[i] - c(k, i);
                        a.se += e.norm_squared();
                        a.errs.push(e.norm());
                        a.bias += e;
                        a.radial += e.dot(&(c(k, i) - centre).normalize());
                        a.n += 1;
                    }
                }
            }
            if visible {
                a.vis += 1;
                if rep_t.is_some_and(|t| within(&t.corners, k)) {
                    a.found += 1;
                }
            }
        }
        if std::env::var("PERFRAME").is_ok() {
            let (mut s2, mut m, mut rad) = (0.0, 0, 0.0);
            for t in &rep.tags {
                let Some(k) = gt.ids.iter().position(|&i| i == t.id) else {
                    continue;
                };
                if !truth.visible[k] {
                    continue;
                }
                let centre = (0..4).map(|i| c(k, i)).sum::<Vector2<f64>>() / 4.0;
                for i in 0..4 {
                    let e = t.corners[i] - c(k, i);
                    if e.norm() < MATCH_PX {
                        s2 += e.norm_squared();
                        m += 1;
                        rad += e.dot(&(c(k, i) - centre).normalize());
                    }
                }
            }
            if std::env::var("TAGS").as_deref() == Ok(file) {
                for t in &rep.tags {
                    let Some(k) = gt.ids.iter().position(|&i| i == t.id) else {
                        continue;
                    };
                    let errs: Vec<String> = (0..4)
                        .map(|i| {
                            let e = t.corners[i] - c(k, i);
                            format!("({:+.2},{:+.2})", e.x, e.y)
                        })
                        .collect();
                    println!(
                        "  tag {:2} edge_rms {:.3} {}",
                        t.id,
                        t.edge_rms_px,
                        errs.join(" ")
                    );
                }
            }
            println!("{file}: rms {:.3} radial {:.3} tags {} σ {:.2} mode {:?} valid {} rms_px {:?} rejected {:?}", (s2 / m.max(1) as f64).sqrt(), rad / m.max(1) as f64, rep.tags.len(), sensor.blur_sigma_px(), rep.mode, rep.valid, rep.pose.as_ref().map(|p| p.rms_px), rep.pose.as_ref().map(|p| p.rejected_ids.clone()));
        }
        if let Some(p) = &rep.pose {
            let (dt, dr) = pose_error(&truth.camera_from_plate, &p.camera_from_plate);
            a.terr.push(dt * 1e6);
            a.rerr.push(dr * 1e3);
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            f64::NAN
        } else {
            v[v.len() / 2]
        }
    };
    println!(
        "{:6} {:>7} {:>4} {:>8} {:>16} {:>8} {:>8} {:>8} {:>8} {:>6} {:>6}",
        "kind", "det", "bad", "rms px", "bias px", "radial", "t um", "r mrad", "ms", "med", "p95"
    );
    for (k, a) in acc.iter_mut() {
        let n = a.n.max(1) as f64;
        println!("{:6} {:>7.4} {:>4} {:>8.4} {:>7.3},{:>7.3} {:>8.4} {:>8.2} {:>8.3} {:>8.2} {:>6.3} {:>6.3}", k, a.found as f64 / a.vis.max(1) as f64, a.bad, (a.se / n).sqrt(), a.bias.x / n, a.bias.y / n, a.radial / n, med(&mut a.terr), med(&mut a.rerr), med(&mut a.t), med(&mut a.errs), { let v = &a.errs; v[v.len() * 95 / 100] });
    }
    Ok(())
}
