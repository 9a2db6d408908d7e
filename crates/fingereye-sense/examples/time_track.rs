//! Times tracking of one data frame many times (profiling aid).
use fingereye_sense::{CameraModel, PlateSensor, SensorConfig};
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
    let cam = CameraModel::load(&dir.join("camera.toml"))?;
    let layout = BoardLayout::load(&dir.join("layout.toml"))?;
    let mut s = PlateSensor::new(cam, layout, TagFamily::tag25h9(), SensorConfig::default())?;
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
        *modes.entry(format!("{:?}", r.mode)).or_insert(0) += 1;
    }
    println!("{modes:?} noisy {}", s.blur_sigma_px());
    println!(
        "{file}: {:.3} ms per frame ({})",
        t0.elapsed().as_secs_f64() * 1e3 / n as f64,
        if acquire { "acquire" } else { "track" }
    );
    Ok(())
}
