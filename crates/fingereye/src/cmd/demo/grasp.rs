//! Demo sections 3 and 4: the delicate-grasp controller on the simulated hand, then the same objects
//! in the MuJoCo twin.

use anyhow::{bail, Context, Result};

use crate::cmd::grasp;

/// Objects of the grasp section: a firm one, the most delicate one (0.01 mm, 150 frames), the fastest.
const GRASP_OBJECTS: [&str; 3] = ["grape", "seaweed", "balloon"];

/// Section 3: the delicate-grasp controller in real time against the simulated hand, per-finger stops
/// at contact onset, then the lift. Returns the section's summary.
pub fn section(seed: u64) -> Result<serde_json::Value> {
    outln!("\n3. delicate grasp (simulated hand and objects, real-time 20 ms control loop)");
    outln!(
        "thumb and index close along the authors' joint-space trajectory; each stops when its own plate's press \
         depth crosses the object's onset threshold (per-finger policy), then the arm lifts 60 mm"
    );
    let presets = fingereye_sense::OnsetPresets::builtin();
    let mut runs = Vec::new();
    for name in GRASP_OBJECTS {
        let preset = presets.get(name)?;
        let run = grasp::simulate(
            preset,
            &grasp::GraspScene {
                seed,
                ..grasp::GraspScene::default()
            },
        )?;
        outln!("");
        grasp::print_run(&run)?;
        let on_time = run
            .report
            .fingers
            .iter()
            .zip(&run.crossing)
            .filter_map(|(f, c)| c.map(|c| (f.stop_frame, c)))
            .all(|(stop, c)| stop.is_some_and(|s| s.abs_diff(c) <= 1));
        if run.broken || !on_time {
            bail!(
                "grasp of {name}: a finger missed its onset by more than one frame or the object broke: the onset \
                 detector or the controller is broken"
            );
        }
        runs.push(run.to_json());
    }
    Ok(serde_json::Value::Array(runs))
}

/// Section 4: the MuJoCo digital twin: the plate springs against K⁻¹F, the delicate grasp on soft
/// and fragile objects, and an expert episode of coin standing.
pub fn twin_section(out: &std::path::Path, seed: u64) -> Result<serde_json::Value> {
    use fingereye_sense::wrench::WrenchModel;
    use fingereye_sim::{HandConfig, PlateSpring, Scene, SceneConfig};
    outln!("\n4. digital twin (MuJoCo {}: our LEAP Hand model with FingerEye plates on six virtual joints)", fingereye_sim::MUJOCO_VERSION);
    let spring = PlateSpring::from_model(&WrenchModel::reference())?;
    let scene = Scene::new(SceneConfig::new(HandConfig::new(spring.clone())))?;
    let plate = scene.plate("index")?.clone();
    let mut state = scene.model.make_data();
    scene.set_configuration(&mut state, &[0.0; 16], [0.0; 3]);
    state.step(250);
    // Each axis alone under a bench load (held in the plate's rest frame): ΔL against K⁻¹F.
    let compliance = spring
        .applied_stiffness()
        .try_inverse()
        .context("the plate stiffness is singular")?;
    let mut settle = Vec::new();
    let mut worst_component = 0.0f64;
    let mut shear_tilt = 0.0;
    for axis in 0..6 {
        let target = if axis < 3 { 0.05e-3 } else { 0.005 };
        let mut w = [0.0; 6];
        w[axis] = spring.k[(axis, axis)] * target;
        let expected = compliance * nalgebra::Vector6::from_column_slice(&w);
        let rest = plate.deformation(&state).as_array();
        for _ in 0..600 {
            plate.apply_wrench_at_rest(&mut state, &w);
            state.step(1);
        }
        let moved = plate.deformation(&state).as_array();
        plate.apply_wrench(&mut state, &[0.0; 6]);
        state.step(600);
        settle.push((moved[axis] - rest[axis]) / expected[axis]);
        for group in [0..3, 3..6] {
            let scale = expected.rows(group.start, 3).amax();
            for i in group {
                worst_component =
                    worst_component.max((moved[i] - rest[i] - expected[i]).abs() / scale);
            }
        }
        if axis == 0 {
            shear_tilt = moved[4] - rest[4];
        }
    }
    outln!(
        "index plate under a bench load on each axis alone (K's own k·0.05 mm | k·5 mrad): settled at {} of K⁻¹F \
         on the loaded axis; every component within {:.2} % of its group's largest; the coupled K turns a \
         {:.0} mN shear along x into a {:.2} mrad tilt about y",
        settle
            .iter()
            .map(|r| format!("{:.4}", r))
            .collect::<Vec<_>>()
            .join(", "),
        100.0 * worst_component,
        1e3 * spring.k[(0, 0)] * 0.05e-3,
        1e3 * shear_tilt
    );
    outln!(
        "delicate grasp on the twin (each object a free body on a support; per-finger stops at each FingerEye's \
         onset, then a 60 mm lift that only the grip carries the object through):"
    );
    let grasps = crate::cmd::sim::twin_grasps(
        &[],
        fingereye_control::StopPolicy::PerFinger,
        0.15,
        false,
        seed,
    )?;
    crate::cmd::sim::print_twin_grasps(&grasps)?;
    let figure = out.join("twin_grasp_dz.png");
    crate::plot::save_png(&crate::cmd::sim::twin_grasp_figure(&grasps)?, &figure)?;
    outln!(
        "wrote {} (press depth against frame per object, with its threshold: the paper's Fig. 4)",
        figure.display()
    );
    // The same grape grasp with the plates read by the sensing pipeline from rendered tip views.
    let rendered = crate::cmd::sim::twin_grasps(
        &["grape".to_owned()],
        fingereye_control::StopPolicy::PerFinger,
        0.0,
        true,
        seed,
    )?;
    let truth = grasps.iter().find(|g| g.object.preset == "grape");
    let mut rendered_worst_m: f64 = 0.0;
    let mut rendered_stops_agree = true;
    for g in &rendered {
        let Some(t) = truth else { continue };
        for (r, f) in g.report.fingers.iter().zip(&t.report.fingers) {
            if r.module.is_none() {
                continue;
            }
            rendered_stops_agree &= r.stop_frame == f.stop_frame;
            for (a, b) in r.press_depth_m.iter().zip(&f.press_depth_m) {
                rendered_worst_m = rendered_worst_m.max((a - b).abs());
            }
        }
    }
    outln!(
        "the grape again, each plate read by the sensing pipeline from its rendered 640 × 480 tip view every \
         frame: stops {} the true-reading run's, press depth within {:.1} µm of the tag frame's truth at worst",
        if rendered_stops_agree { "equal to" } else { "DIFFERENT from" },
        rendered_worst_m * 1e6
    );
    let coin = match fingereye_sim::tasks::by_name("coin") {
        Some(task) => {
            let scene = fingereye_sim::build_scene(task.as_ref(), HandConfig::new(spring))?;
            let mut state = scene.model.make_data();
            let r =
                fingereye_sim::run_episode(task.as_ref(), &scene, &mut state, None, seed, 0, true)?;
            outln!(
                "coin standing, expert, seed {seed}: {} after {} control steps ({:.1} s), final progress {:.2}",
                if r.success { "SUCCESS" } else { "failure" },
                r.steps,
                r.steps as f64 * fingereye_sim::task::CONTROL_DT,
                r.final_progress
            );
            serde_json::to_value(&r).context("encoding the episode")?
        }
        None => {
            outln!("coin standing: not available in this build");
            serde_json::Value::Null
        }
    };
    if settle.iter().any(|r| (r - 1.0).abs() > 0.01)
        || worst_component > 0.01
        || grasps
            .iter()
            .chain(&rendered)
            .any(|g| g.broken || !g.carried)
        || !rendered_stops_agree
        || !(rendered_worst_m < 30e-6)
    {
        bail!(
            "the twin is outside its bounds (plate settle {settle:?} of K⁻¹F, worst component {worst_component:.2e}, \
             an object broke or was dropped, or the rendered grape grasp is {:.1} µm off or stopped elsewhere)",
            rendered_worst_m * 1e6
        );
    }
    Ok(serde_json::json!({
        "plate_settle_ratio": settle,
        "plate_worst_component": worst_component,
        "grasps": grasps,
        "rendered_grape": {
            "stops_agree": rendered_stops_agree,
            "worst_press_depth_error_m": rendered_worst_m,
        },
        "coin_episode": coin,
    }))
}
