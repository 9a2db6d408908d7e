//! `fingereye sim render`, rollout videos, and `fingereye bench render`: the twin's simulated
//! cameras (wgpu), the sensing pipeline on the rendered tip images, and the W+T tactile maps.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use fingereye_sense::SensorConfig;
use fingereye_sim::cameras::{
    CameraRigConfig, CameraSelection, Randomization, StageTimes, TwinCameras,
};
use fingereye_sim::sensing::{LoopSensing, SensedPlate};
use fingereye_sim::tactile::TactileSensor;
use fingereye_sim::task::substeps;
use fingereye_sim::{Scene, State, Task};
use image::RgbImage;
use plotters::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::cli::{BenchRenderArgs, SimRenderArgs};

/// The camera rig: `path`'s TOML or the built-in default.
pub fn rig(path: Option<&Path>) -> Result<CameraRigConfig> {
    match path {
        Some(p) => CameraRigConfig::load(p).with_context(|| format!("camera rig {}", p.display())),
        None => Ok(CameraRigConfig::default()),
    }
}

/// One labelled tile of a contact sheet.
pub struct Tile<'a> {
    /// Caption.
    pub label: String,
    /// Image.
    pub image: &'a RgbImage,
}

/// Tiles `tiles` left to right in rows of `cols`, each scaled to `cell` px wide (height by aspect),
/// with its caption; `border` colours a frame round the sheet (e.g. the success overlay).
pub fn contact_sheet(
    tiles: &[Tile<'_>],
    cols: usize,
    cell: u32,
    footer: &str,
    border: Option<[u8; 3]>,
) -> Result<RgbImage> {
    crate::plot::register_font()?;
    let cols = cols.max(1);
    let rows = tiles.len().div_ceil(cols);
    let cell_h = tiles
        .iter()
        .map(|t| cell * t.image.height() / t.image.width().max(1))
        .max()
        .unwrap_or(cell);
    let (pad, caption, foot) = (6u32, 18u32, 24u32);
    let w = cols as u32 * (cell + pad) + pad;
    let h = rows as u32 * (cell_h + caption + pad) + pad + foot;
    let mut sheet = RgbImage::from_pixel(w, h, image::Rgb([24, 24, 28]));
    for (i, t) in tiles.iter().enumerate() {
        let (c, r) = ((i % cols) as u32, (i / cols) as u32);
        let th = cell * t.image.height() / t.image.width().max(1);
        let scaled =
            image::imageops::resize(t.image, cell, th, image::imageops::FilterType::Triangle);
        let (x0, y0) = (
            pad + c * (cell + pad),
            pad + r * (cell_h + caption + pad) + caption,
        );
        image::imageops::overlay(&mut sheet, &scaled, i64::from(x0), i64::from(y0));
    }
    let mut buf = sheet.into_raw();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let style = (crate::plot::FONT, 14)
            .into_font()
            .color(&RGBColor(230, 230, 230));
        for (i, t) in tiles.iter().enumerate() {
            let (c, r) = ((i % cols) as u32, (i / cols) as u32);
            let (x0, y0) = (pad + c * (cell + pad), pad + r * (cell_h + caption + pad));
            root.draw_text(&t.label, &style, (x0 as i32, y0 as i32 + 2))
                .context("drawing a caption")?;
        }
        let fstyle = (crate::plot::FONT, 16)
            .into_font()
            .color(&RGBColor(240, 240, 240));
        root.draw_text(footer, &fstyle, (pad as i32, (h - foot + 4) as i32))
            .context("drawing the footer")?;
        if let Some(b) = border {
            let color = RGBColor(b[0], b[1], b[2]);
            for k in 0..4 {
                root.draw(&Rectangle::new(
                    [(k, k), (w as i32 - 1 - k, h as i32 - 1 - k)],
                    color.stroke_width(1),
                ))
                .context("drawing the border")?;
            }
        }
        root.present().context("drawing the sheet")?;
    }
    RgbImage::from_raw(w, h, buf).context("contact sheet buffer")
}

/// A tactile map as an RGB image, scaled up 3×.
pub fn tactile_image(m: &fingereye_sim::tactile::TactileMap) -> RgbImage {
    let g = m.to_image();
    let g = image::imageops::resize(
        &g,
        g.width() * 3,
        g.height() * 3,
        image::imageops::FilterType::Nearest,
    );
    RgbImage::from_fn(g.width(), g.height(), |x, y| {
        let v = g.get_pixel(x, y).0[0];
        image::Rgb([v, (f32::from(v) * 0.6) as u8, 255 - v / 2])
    })
}

/// What `render_step` leaves: every camera's image by slot name, tactile maps, plate readings.
pub struct StepViews {
    /// (slot name, image), in slot order.
    pub images: Vec<(String, RgbImage)>,
    /// Tactile maps (index, thumb).
    pub tactile: Vec<fingereye_sim::tactile::TactileMap>,
    /// Sensing pipeline readings per module, against the twin's truth.
    pub readings: Vec<SensedPlate>,
    /// Task verdict at this step.
    pub success: bool,
    /// Control steps run.
    pub step: usize,
}

/// Resets `task` from `seed`, tares the sensing pipeline on the reset render, runs the expert for
/// `steps` control steps, and renders every camera there.
pub fn render_step(
    task: &dyn Task,
    scene: &Scene,
    rig: &CameraRigConfig,
    seed: u64,
    steps: usize,
    randomize: bool,
) -> Result<StepViews> {
    let select = CameraSelection {
        policy: true,
        sensing: true,
        third: true,
    };
    let rand = if randomize {
        Randomization::on()
    } else {
        Randomization::off()
    };
    let mut cams = TwinCameras::new(scene, rig, select, 1, rand, seed)?;
    let mut sensing = LoopSensing::new(&cams, &SensorConfig::default())?;
    let mut tactile = TactileSensor::new(scene, &["index", "thumb"])?;
    let mut state: State = scene.model.make_data();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut episode = task.reset(scene, &mut state, &mut rng, randomize)?;
    episode.seed = seed;
    cams.reset_env(0, seed);
    cams.render(scene, &[&state])?;
    sensing.tare(&cams, scene, &state, 0)?;
    let mut expert = task.expert(&episode);
    let n_sub = substeps(scene);
    let mut success = false;
    for step in 0..steps {
        let a = expert.act(scene, &state, &episode, step);
        task.apply(scene, &mut state, &episode, &a);
        state.step(n_sub);
        success |= task.evaluate(scene, &state, &episode).success;
    }
    cams.render(scene, &[&state])?;
    let readings = sensing.read(&cams, scene, &state, 0)?;
    let mut images = Vec::new();
    for (i, s) in cams.slots().to_vec().iter().enumerate() {
        images.push((s.name.clone(), cams.image(0, i)?));
    }
    let mut maps = Vec::new();
    tactile.measure(scene, &state, &mut maps);
    Ok(StepViews {
        images,
        tactile: maps,
        readings,
        success,
        step: steps,
    })
}

/// Writes every view of `v` as `<name>.png`, the tactile maps, and `views.png` (the contact sheet).
pub fn write_views(v: &StepViews, out: &Path, title: &str) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut written = Vec::new();
    for (name, img) in &v.images {
        let p = out.join(format!("{name}.png"));
        img.save(&p)
            .with_context(|| format!("writing {}", p.display()))?;
        written.push(p);
    }
    let tactile: Vec<RgbImage> = v.tactile.iter().map(tactile_image).collect();
    for (m, img) in v.tactile.iter().zip(&tactile) {
        let p = out.join(format!("{}_tactile.png", m.module));
        img.save(&p)
            .with_context(|| format!("writing {}", p.display()))?;
        written.push(p);
    }
    let mut tiles: Vec<Tile<'_>> = v
        .images
        .iter()
        .map(|(n, i)| Tile {
            label: format!("{n} ({}×{})", i.width(), i.height()),
            image: i,
        })
        .collect();
    for (m, img) in v.tactile.iter().zip(&tactile) {
        tiles.push(Tile {
            label: format!("{} tactile (max {:.2} mm)", m.module, m.max() * 1e3),
            image: img,
        });
    }
    let sheet = contact_sheet(&tiles, 4, 320, title, None)?;
    let p = out.join("views.png");
    sheet
        .save(&p)
        .with_context(|| format!("writing {}", p.display()))?;
    written.push(p);
    Ok(written)
}

/// Prints the sensing readings against the truth.
pub fn print_readings(readings: &[SensedPlate]) -> Result<()> {
    for r in readings {
        let e = r.delta_l_true.as_array();
        match r.delta_l.map(|d| d.as_array()) {
            Some(d) => outln!(
                "  {:>6}: {} tags; ΔL estimated [{:+.4} {:+.4} {:+.4}] mm [{:+.3} {:+.3} {:+.3}] mrad, true [{:+.4} {:+.4} {:+.4}] mm [{:+.3} {:+.3} {:+.3}] mrad",
                r.module, r.tags_used,
                d[0] * 1e3, d[1] * 1e3, d[2] * 1e3, d[3] * 1e3, d[4] * 1e3, d[5] * 1e3,
                e[0] * 1e3, e[1] * 1e3, e[2] * 1e3, e[3] * 1e3, e[4] * 1e3, e[5] * 1e3
            ),
            None => outln!(
                "  {:>6}: invalid ({}); true ΔL [{:+.4} {:+.4} {:+.4}] mm",
                r.module,
                r.invalid_reason.as_deref().unwrap_or("?"),
                e[0] * 1e3,
                e[1] * 1e3,
                e[2] * 1e3
            ),
        }
    }
    Ok(())
}

/// Runs `fingereye sim render`.
pub fn render(args: &SimRenderArgs) -> Result<ExitCode> {
    let task = crate::cmd::sim::task(&args.task)?;
    let scene = fingereye_sim::build_scene(task.as_ref(), crate::cmd::sim::hand(None)?)?;
    let rig = rig(args.cameras.as_deref())?;
    let t0 = Instant::now();
    let v = render_step(
        task.as_ref(),
        &scene,
        &rig,
        args.seed,
        args.step as usize,
        args.randomize,
    )?;
    let title = format!(
        "{} seed {} step {}{}",
        task.name(),
        args.seed,
        v.step,
        if args.randomize { " (randomised)" } else { "" }
    );
    let written = write_views(&v, &args.out, &title)?;
    outln!(
        "sim render: task {}, seed {}, control step {}, randomisation {}: {} files in {} ({:.1} s)",
        task.name(),
        args.seed,
        v.step,
        if args.randomize { "on" } else { "off" },
        written.len(),
        args.out.display(),
        t0.elapsed().as_secs_f64()
    );
    outln!("sensing pipeline on the 640×480 tip renders (tared at reset):");
    print_readings(&v.readings)?;
    if args.json {
        outln!(
            "{}",
            serde_json::json!({
                "files": written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
                "readings": v.readings,
                "tactile_max_mm": v.tactile.iter().map(|m| f64::from(m.max()) * 1e3).collect::<Vec<_>>(),
            })
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Whether `cmd` is on PATH.
pub fn which(cmd: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|d| d.join(cmd).is_file()))
}

/// Runs `fingereye bench render`: five-view sets (index and thumb tip + root, wrist; 256 × 192)
/// per second for 1, 2, 4, 8 environments per submit, where the time goes (the same frame split into
/// one submit per stage: CPU prepare, world pass, compose pass, copy + map), and MuJoCo's own
/// renderer on the same scene and views in the same run as the anchor (when its Python bindings are
/// installed).
pub fn bench(args: &BenchRenderArgs) -> Result<ExitCode> {
    let task = crate::cmd::sim::task("coin")?;
    let scene = fingereye_sim::build_scene(task.as_ref(), crate::cmd::sim::hand(None)?)?;
    let rig = CameraRigConfig::default();
    let select = CameraSelection {
        policy: true,
        sensing: false,
        third: false,
    };
    let mut rows = Vec::new();
    let mut adapter = String::new();
    for &envs in &args.envs {
        if envs == 0 || envs > 64 {
            bail!("--envs {envs}: must be 1 to 64");
        }
        let mut cams = TwinCameras::new(&scene, &rig, select, envs, Randomization::off(), 0)?;
        adapter = format!(
            "{}; views without sub-rays composed {}",
            cams.renderer().adapter_name(),
            if cams.renderer().host_compose() {
                "on the host"
            } else {
                "in the compose pass"
            }
        );
        let mut states: Vec<State> = (0..envs).map(|_| scene.model.make_data()).collect();
        for (i, s) in states.iter_mut().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(i as u64);
            task.reset(&scene, s, &mut rng, true)?;
        }
        let refs: Vec<&State> = states.iter().collect();
        for _ in 0..3 {
            cams.render(&scene, &refs)?;
        }
        let t = Instant::now();
        for _ in 0..args.frames {
            cams.render(&scene, &refs)?;
        }
        let dt = t.elapsed().as_secs_f64();
        let sets = (envs as f64) * f64::from(args.frames) / dt;
        outln!(
            "{envs:>2} env(s) per submit: {:.2} ms per submit, {sets:.1} five-view sets/s ({:.0} views/s)",
            dt / f64::from(args.frames) * 1e3,
            sets * 5.0
        );
        rows.push((envs, sets));
        // Where the time goes: the same frame as one submit per stage (medians of a few frames).
        let mut prof = Vec::new();
        for _ in 0..args.frames.clamp(3, 15) {
            prof.push(cams.profile(&scene, &refs)?);
        }
        let med = |f: &dyn Fn(&StageTimes) -> f64| {
            let mut v: Vec<f64> = prof.iter().map(f).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2] * 1e3
        };
        let p0 = prof[0];
        outln!(
            "    stages (one submit each, median ms): prepare {:.2}, world pass {:.2} ({} triangles, {:.2} Mpx), compose pass {:.2} ({:.2} Mpx out), copy + map {:.2} (of which {:.2} composing on the host)",
            med(&|t| t.prepare_s),
            med(&|t| t.world_s),
            p0.triangles,
            p0.world_pixels as f64 * 1e-6,
            med(&|t| t.compose_s),
            p0.output_pixels as f64 * 1e-6,
            med(&|t| t.readback_s),
            med(&|t| t.host_compose_s)
        );
    }
    let plate_ms = tag_plate_reference_ms(args.frames.min(10))?;
    outln!(
        "tag-plate reference renderer (fingereye-tags on the CPU, one 640 × 480 tip view at 4× supersampling, one thread): {plate_ms:.1} ms per frame"
    );
    let anchor = mujoco_anchor(&scene, &rig, &args.python, args.frames)?;
    let base = rows.first().map_or(0.0, |r| r.1);
    match anchor {
        Some(a) => outln!(
            "anchor: MuJoCo's renderer (Python bindings, EGL/llvmpipe, shadows off) on the same scene and five views: {a:.1} sets/s; ours/MuJoCo at 1 env: {:.2}× (by envs per submit: {})",
            base / a,
            rows.iter()
                .map(|(e, s)| format!("{e}: {:.2}×", s / a))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        None => outln!("anchor: MuJoCo's Python renderer not available (scripts/setup.sh --python); no ratio"),
    }
    outln!("adapter: {adapter}");
    if args.json {
        outln!(
            "{}",
            serde_json::json!({
                "adapter": adapter,
                "sets_per_s": rows.iter().map(|(e, s)| serde_json::json!({"envs": e, "sets_per_s": s})).collect::<Vec<_>>(),
                "mujoco_sets_per_s": anchor,
                "tag_plate_reference_ms": plate_ms,
                "ratio_vs_mujoco": anchor.map(|a| base / a),
            })
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Median time of the CPU reference renderer of `fingereye-tags` (the images of the sensing tests and the
/// simulated calibration) on the simulated tip camera, ms per frame.
fn tag_plate_reference_ms(frames: u32) -> Result<f64> {
    use fingereye_tags::render::{render_plate, RenderOptions};
    let cam = fingereye_sense::CameraModel::simulated_tip();
    let layout = fingereye_tags::BoardLayout::fingereye_default();
    let family = fingereye_tags::TagFamily::tag25h9();
    let pose = nalgebra::Isometry3::translation(0.0, 0.0, 10e-3);
    let mut times = Vec::with_capacity(frames as usize);
    for seed in 0..=u64::from(frames) {
        let opts = RenderOptions {
            seed,
            ..RenderOptions::default()
        };
        let t = Instant::now();
        render_plate(&cam, &pose, &layout, &family, &opts)?;
        // The first frame warms caches and is not counted.
        if seed > 0 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2] * 1e3)
}

/// Five 256 × 192 views per set through MuJoCo's renderer in Python (`bench/mujoco_render.py`), on
/// the same MJCF: sets per second, or `None` when the bindings are missing.
fn mujoco_anchor(
    scene: &Scene,
    rig: &CameraRigConfig,
    python: &str,
    frames: u32,
) -> Result<Option<f64>> {
    let script = crate::source_file("bench/mujoco_render.py");
    let ok = std::process::Command::new(python)
        .args(["-c", "import mujoco"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok || !script.is_file() {
        return Ok(None);
    }
    let dir = std::env::temp_dir().join(format!("fingereye-bench-render-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let xml = dir.join("scene.xml");
    std::fs::write(&xml, scene.config.mjcf())?;
    let out = std::process::Command::new(python)
        .arg(&script)
        .arg(&xml)
        .args(["--frames", &frames.to_string()])
        .args([
            "--width",
            &rig.policy_size[0].to_string(),
            "--height",
            &rig.policy_size[1].to_string(),
        ])
        .env("MUJOCO_GL", "egl")
        .output()
        .context("running bench/mujoco_render.py")?;
    let _ = std::fs::remove_dir_all(&dir);
    if !out.status.success() {
        tracing::warn!(
            "bench/mujoco_render.py failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        return Ok(None);
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value = text
        .lines()
        .last()
        .and_then(|l| serde_json::from_str(l).ok())
        .context("bench/mujoco_render.py printed no JSON line")?;
    Ok(v["sets_per_s"].as_f64())
}
