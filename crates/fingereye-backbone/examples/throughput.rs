//! Summary throughput of the default backbone through tract on every core, and the same model on the
//! same input through onnxruntime's Python package (`bench/backbone_ort.py`), in one run. The
//! `fingereye bench cache` command does the same (plus the whole cache over a dataset); this example
//! needs only this crate:
//!
//! ```sh
//! cargo run --release -p fingereye-backbone --example throughput -- [IMAGES] [PYTHON]
//! ```

use std::time::Instant;

use fingereye_backbone::{Backbone, OnnxBackbone, RgbImage};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(64);
    let python = args.next().unwrap_or_else(|| "python3".into());
    let m = OnnxBackbone::default_model()?;
    let img_path = fingereye_backbone::default_config_path()
        .with_file_name("test")
        .join("chelsea_256x192.png");
    let img = image::open(&img_path)?.to_rgb8();
    let threads = rayon::current_num_threads();
    let views: Vec<RgbImage<'_>> = (0..n)
        .map(|_| RgbImage::new(img.width(), img.height(), img.as_raw()))
        .collect();
    let first = m.summarize(&views[..threads.min(n)])?;
    let t = Instant::now();
    m.summarize(&views)?;
    let ours = n as f64 / t.elapsed().as_secs_f64();
    println!("tract: {ours:.1} images/s ({n} images, {threads} threads)");
    let input = m.preprocess(0, &views[0])?;
    let tmp = std::env::temp_dir().join(format!("fe-throughput-{}.f32", std::process::id()));
    std::fs::write(
        &tmp,
        input
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect::<Vec<u8>>(),
    )?;
    let out = std::process::Command::new(python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../bench/backbone_ort.py"
        ))
        .arg(m.model_path())
        .arg(&tmp)
        .arg(n.to_string())
        .arg("16")
        .arg(threads.to_string())
        .arg(m.output_name())
        .output()?;
    let _ = std::fs::remove_file(&tmp);
    let line = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = serde_json::from_str(
        line.lines()
            .find(|l| l.starts_with('{'))
            .ok_or("no JSON from backbone_ort.py")?,
    )?;
    let ort = v["images_per_s"].as_f64().ok_or("no images_per_s")?;
    let diff = v["summary0"]
        .as_array()
        .map(|a| {
            a.iter()
                .zip(&first)
                .map(|(x, y)| (x.as_f64().unwrap_or(f64::NAN) - f64::from(*y)).abs())
                .fold(0.0, f64::max)
        })
        .unwrap_or(f64::NAN);
    println!(
        "onnxruntime {}: {ort:.1} images/s ({} threads, batch 16); ratio tract/onnxruntime {:.2}; max |Δ| {diff:.2e}",
        v["onnxruntime"], v["threads"], ours / ort
    );
    Ok(())
}
