//! Times N tracked frames of one or more data frames (profiling aid).
//! `cargo run --release -p fingereye-sense --example time_track -- FILE[,FILE…] N`
//! Environment: `ACQ=1` times acquisition instead; `NOSIZE=1` disables the size correction;
//! `TRACE=1` prints each frame's blur, reprojection RMS and tag count.
use fingereye_sense::{CameraModel, PlateSensor, SensorConfig, TrackMode};
use fingereye_tags::{BoardLayout, TagFamily};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = std::path::PathBuf::from("../shared/data/tags");
    let file = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "f000_clean.png".into());
    let n: usize = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(500);
    let acquire = std::env::var("ACQ").is_ok();
    let trace = std::env::var("TRACE").is_ok();
    let cam = CameraModel::load(&dir.join("camera.toml"))?;
    let layout = BoardLayout::load(&dir.join("layout.toml"))?;
    let mut cfg = SensorConfig::default();
    if std::env::var("NOBLUR").is_ok() {
        cfg.tracker.blur_correction = false;
    }
    if std::env::var("NOSIZE").is_ok() {
        cfg.tracker.size_correction = false;
    }
    let mut s = PlateSensor::new(cam, layout, TagFamily::tag25h9(), cfg)?;
    let files: Vec<String> = file.split(',').map(String::from).collect();
    let imgs: Vec<image::GrayImage> = files
        .iter()
        .map(|f| image::open(dir.join(f)).map(|i| i.to_luma8()))
        .collect::<Result<_, _>>()?;
    s.process(&imgs[0])?;
    let mut modes = std::collections::BTreeMap::new();
    let t0 = std::time::Instant::now();
    for i in 0..n {
        if acquire {
            s.reset_tracking();
        }
        let r = s.process(&imgs[i % imgs.len()])?;
        assert!(r.valid);
        let (mode, rms, tags) = (
            r.mode,
            r.pose.as_ref().map_or(0.0, |p| p.rms_px),
            r.tags.len(),
        );
        let t = r
            .pose
            .as_ref()
            .map(|p| p.camera_from_plate.translation.vector * 1e6)
            .unwrap_or_default();
        let rv = r
            .pose
            .as_ref()
            .map(|p| p.camera_from_plate.rotation.scaled_axis() * 1e3)
            .unwrap_or_default();
        if trace {
            eprintln!(
                "   t µm ({:.3}, {:.3}, {:.3}) r mrad ({:.4}, {:.4}, {:.4})",
                t.x,
                t.y,
                t.z - 1e4,
                rv.x,
                rv.y,
                rv.z
            );
        }
        *modes.entry(format!("{mode:?}")).or_insert(0) += 1;
        if trace || (!acquire && mode == TrackMode::Acquire) {
            eprintln!(
                "frame {i}: {mode:?} σ {:.3} rms {rms:.3} px, {tags} tags",
                s.blur_sigma_px()
            );
        }
    }
    println!("{modes:?}");
    println!(
        "{file}: {:.3} ms per frame ({})",
        t0.elapsed().as_secs_f64() * 1e3 / n as f64,
        if acquire { "acquire" } else { "track" }
    );
    Ok(())
}
