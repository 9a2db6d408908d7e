//! Demo section 5: the twin's cameras rendered by the batched renderer, and the sensing pipeline reading
//! the rendered tip views under known loads.

use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use fingereye_sense::SensorConfig;
use fingereye_sim::cameras::{CameraRigConfig, CameraSelection, Randomization, TwinCameras};
use fingereye_sim::sensing::LoopSensing;
use fingereye_sim::Scene;

use crate::cmd::render::{print_readings, render_step, write_views};

/// Demo section 5: every camera of a coin-standing step (PNGs in `out/views/`), the sensing pipeline
/// on rendered tip images through a pressing sequence against the twin's truth, and the tactile maps.
pub fn section(out: &Path, seed: u64) -> Result<serde_json::Value> {
    use fingereye_sense::wrench::WrenchModel;
    use fingereye_sim::{HandConfig, PlateSpring, SceneConfig};
    outln!("\n5. simulated cameras (wgpu; FingerEye tip + root per module, wrist, third-person; tactile maps)");
    let task = crate::cmd::sim::task("coin")?;
    let scene = fingereye_sim::build_scene(task.as_ref(), crate::cmd::sim::hand(None)?)?;
    let rig = CameraRigConfig::default();
    let t = Instant::now();
    let v = render_step(task.as_ref(), &scene, &rig, seed, 12, false)?;
    let dir = out.join("views");
    let written = write_views(
        &v,
        &dir,
        &format!("coin standing, seed {seed}, control step 12, expert"),
    )?;
    outln!(
        "coin standing at control step 12: {} views + 2 tactile maps rendered in {:.1} s (incl. setup and 12 steps) → {}/ ({} files; views.png is the contact sheet)",
        v.images.len(),
        t.elapsed().as_secs_f64(),
        dir.display(),
        written.len()
    );
    outln!("sensing pipeline on the 640×480 tip renders (tared at reset), against the twin:");
    print_readings(&v.readings)?;
    // A press on the index plate, read from rendered images.
    let spring = PlateSpring::from_model(&WrenchModel::reference())?;
    let scene = Scene::new(SceneConfig::new(HandConfig::new(spring)))?;
    let select = CameraSelection {
        policy: false,
        sensing: true,
        third: false,
    };
    let mut cams = TwinCameras::new(&scene, &rig, select, 1, Randomization::off(), seed)?;
    let mut sensing = LoopSensing::new(&cams, &SensorConfig::default())?;
    let mut state = scene.model.make_data();
    state.step(50);
    cams.render(&scene, &[&state])?;
    sensing.tare(&cams, &scene, &state, 0)?;
    let index = scene
        .plates
        .iter()
        .position(|p| p.module == "index")
        .context("index plate")?;
    let (mut et, mut er, mut deepest) = (Vec::new(), Vec::new(), 0f64);
    for k in 1..=8 {
        let s = f64::from(k) / 8.0;
        let w = [0.04 * s, -0.03 * s, -0.5 * s, 0.0008 * s, -0.0006 * s, 0.0];
        scene.plates[index].hold_wrench(&mut state, &w, 150);
        scene.plates[index].apply_wrench(&mut state, &w);
        cams.render(&scene, &[&state])?;
        for r in sensing.read(&cams, &scene, &state, 0)? {
            if let Some((t, q)) = r.delta_l_error() {
                et.push(t);
                er.push(q);
                if r.module == "index" {
                    deepest = deepest.min(r.delta_l_true.translation.z);
                }
            }
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let (mt, mr) = (med(&mut et), med(&mut er));
    outln!(
        "press on the index plate to {:.3} mm (8 steps, both modules read): ΔL error median {:.3} µm, {:.4} mrad over {} readings (bounds 2 µm, 0.2 mrad)",
        -deepest * 1e3,
        mt * 1e6,
        mr * 1e3,
        et.len()
    );
    let stats = cams.renderer().stats();
    outln!(
        "renderer: {}; {:.1} ms per two-view 640×480 sensing frame",
        cams.renderer().adapter_name(),
        stats.total_s / stats.frames.max(1) as f64 * 1e3
    );
    if !(mt < 2e-6 && mr < 0.2e-3) || et.len() < 16 {
        bail!("the pipeline on rendered images is outside its bounds: {mt} m, {mr} rad over {} readings", et.len());
    }
    Ok(serde_json::json!({
        "views": written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "readings_step12": v.readings,
        "press_delta_l_error_median": {"m": mt, "rad": mr, "readings": et.len(), "deepest_m": deepest},
        "tactile_max_mm": v.tactile.iter().map(|m| f64::from(m.max()) * 1e3).collect::<Vec<_>>(),
        "adapter": cams.renderer().adapter_name(),
    }))
}
