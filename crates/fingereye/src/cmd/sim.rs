//! `fingereye sim run` and `fingereye bench sim`: the digital twin's rollouts and its speed.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use fingereye_sense::wrench::WrenchModel;
use fingereye_sim::task::{episode_seed, run_episode, substeps};
use fingereye_sim::{
    build_scene, rollout_expert, tasks, wilson_ci95, HandConfig, PlateSpring, Task,
};
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::{BenchSimArgs, SimGraspArgs, SimRunArgs};

/// The task called `name`, or an error listing the known ones.
pub fn task(name: &str) -> Result<Box<dyn Task>> {
    tasks::by_name(name).with_context(|| {
        format!(
            "unknown or unavailable task {name:?}; tasks: {}",
            tasks::NAMES.join(", ")
        )
    })
}

/// The hand with the plates of `plate` (a wrench model file) or of the reference plate.
pub fn hand(plate: Option<&std::path::Path>) -> Result<HandConfig> {
    let model = match plate {
        Some(p) => WrenchModel::load(p).context("reading the plate's wrench model")?,
        None => WrenchModel::reference(),
    };
    let spring = PlateSpring::from_model(&model)?;
    Ok(HandConfig::new(spring))
}

/// Runs `fingereye sim run`.
pub fn run(args: &SimRunArgs) -> Result<ExitCode> {
    if args.policy != "expert" {
        bail!(
            "policy {:?} is not available: only `expert` (the task's scripted expert) runs in the twin so far",
            args.policy
        );
    }
    let task = task(&args.task)?;
    let scene = build_scene(task.as_ref(), hand(args.plate.as_deref())?)?;
    let n = args.episodes as usize;
    let randomize = !args.no_randomize;
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .context("starting the worker threads")?;
    outln!(
        "sim run: task {}, expert, {n} episodes, seed {}, randomisation {}, {threads} thread(s), {} physics steps per 0.1 s control step",
        task.name(),
        args.seed,
        if randomize { "on" } else { "off" },
        substeps(&scene)
    );
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template("episodes {bar:40} {pos}/{len} ({elapsed}, eta {eta})")
            .context("progress bar style")?,
    );
    let t = Instant::now();
    let results = pool.install(|| {
        rollout_expert(task.as_ref(), &scene, n, args.seed, randomize, &|done| {
            bar.set_position(done as u64)
        })
    })?;
    bar.finish_and_clear();
    let wall = t.elapsed().as_secs_f64();
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("sim-{}-{}.jsonl", task.name(), args.seed))
    });
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut file = std::io::BufWriter::new(
        std::fs::File::create(&out).with_context(|| format!("creating {}", out.display()))?,
    );
    for r in &results {
        writeln!(
            file,
            "{}",
            serde_json::to_string(r).context("encoding a result")?
        )
        .with_context(|| format!("writing {}", out.display()))?;
    }
    file.flush()
        .with_context(|| format!("writing {}", out.display()))?;
    let successes = results.iter().filter(|r| r.success).count();
    let (lo, hi) = wilson_ci95(successes, n);
    let steps: usize = results.iter().map(|r| r.steps).sum();
    outln!(
        "{}: {successes}/{n} successes, success rate {:.3} (95 % CI {:.3}–{:.3}, Wilson); {} control steps in {:.1} s \
         ({:.0} control steps/s over {threads} thread(s))",
        task.name(),
        successes as f64 / n as f64,
        lo,
        hi,
        steps,
        wall,
        steps as f64 / wall
    );
    outln!("wrote {}", out.display());
    if let Some(dir) = &args.video {
        // The same episodes again through the episode loop, their cameras rendered every step.
        let k = (args.video_episodes as usize).min(n);
        let mut twin = fingereye_episode::twin::TwinConfig::new(1);
        twin.randomize = randomize;
        let result = crate::cmd::eval::evaluate(crate::cmd::eval::EvalPlan {
            episodes: Some(k),
            video: Some((dir.clone(), k)),
            ..crate::cmd::eval::EvalPlan::new(
                task.as_ref(),
                &scene,
                crate::cmd::eval::Actor::Expert,
                args.seed,
                twin,
            )
        })?;
        for f in &result.videos {
            outln!("video: {}", f.display());
        }
    }
    if args.json {
        let j = serde_json::json!({
            "task": task.name(),
            "episodes": n,
            "successes": successes,
            "success_rate": successes as f64 / n as f64,
            "ci95": [lo, hi],
        });
        outln!("{j}");
    }
    Ok(ExitCode::SUCCESS)
}

/// Where `bench sim` writes the model files it hands to Python.
fn bench_dir() -> PathBuf {
    std::env::temp_dir().join(format!("fingereye-bench-sim-{}", std::process::id()))
}

/// Runs `fingereye bench sim`.
pub fn bench(args: &BenchSimArgs) -> Result<ExitCode> {
    let steps = args.steps as usize;
    let dir = bench_dir();
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    outln!(
        "bench sim: {steps} control steps (0.1 s each) per task on one core; raw = physics only with the hand held, \
         the same model file stepped by MuJoCo's Python bindings in the same run; episode = our full loop with the expert"
    );
    outln!(
        "{:<5} {:>9} {:>22} {:>22} {:>12} {:>22}",
        "task",
        "substeps",
        "raw Rust ctl steps/s",
        "raw Python ctl steps/s",
        "Rust/Python",
        "episode ctl steps/s"
    );
    let mut python_note = None;
    for name in std::iter::once("hand").chain(tasks::NAMES) {
        // "hand": the hand alone over the table, so the anchor ratio exists even without tasks.
        let task = if name == "hand" {
            None
        } else {
            match tasks::by_name(name) {
                Some(t) => Some(t),
                None => {
                    outln!("{name:<5} (not available)");
                    continue;
                }
            }
        };
        let scene = match &task {
            Some(t) => build_scene(t.as_ref(), hand(None)?)?,
            None => fingereye_sim::Scene::new(fingereye_sim::SceneConfig::new(hand(None)?))?,
        };
        let n_sub = substeps(&scene);
        // Raw physics: the reference configuration, controls zero, as the Python script does.
        let mut state = scene.model.make_data();
        state.step(n_sub);
        let t = Instant::now();
        state.step(steps * n_sub);
        let rust_raw = steps as f64 / t.elapsed().as_secs_f64();
        // Our loop: expert episodes back to back until `steps` control steps are done.
        let episode_rate = match &task {
            Some(task) => {
                let mut state = scene.model.make_data();
                let (mut done, mut i) = (0usize, 0usize);
                let t = Instant::now();
                while done < steps {
                    let r = run_episode(
                        task.as_ref(),
                        &scene,
                        &mut state,
                        None,
                        episode_seed(0, i),
                        i,
                        true,
                    )?;
                    done += r.steps;
                    i += 1;
                }
                Some(done as f64 / t.elapsed().as_secs_f64())
            }
            None => None,
        };
        let file = dir.join(format!("{name}.xml"));
        std::fs::write(&file, scene.config.mjcf())
            .with_context(|| format!("writing {}", file.display()))?;
        let py = std::process::Command::new(&args.python)
            .arg(crate::source_file("bench/mujoco_steps.py"))
            .arg(&file)
            .arg(steps.to_string())
            .arg(n_sub.to_string())
            .output();
        let python_raw = match py {
            Ok(o) if o.status.success() => {
                let v: serde_json::Value = serde_json::from_slice(
                    o.stdout
                        .split(|b| *b == b'\n')
                        .find(|l| l.starts_with(b"{"))
                        .unwrap_or_default(),
                )
                .context("reading the Python bench's JSON")?;
                if v["mujoco"].as_str() != Some(fingereye_sim::MUJOCO_VERSION) {
                    python_note = Some(format!(
                        "the Python bindings are MuJoCo {} (ours {}): the ratio compares different releases",
                        v["mujoco"], fingereye_sim::MUJOCO_VERSION
                    ));
                }
                v["control_steps_per_s"].as_f64()
            }
            Ok(o) => {
                python_note = Some(format!(
                    "the Python anchor failed ({}): install it with scripts/setup.sh --python",
                    String::from_utf8_lossy(&o.stderr)
                        .lines()
                        .last()
                        .unwrap_or("no message")
                ));
                None
            }
            Err(e) => {
                python_note = Some(format!("could not start {}: {e}", args.python));
                None
            }
        };
        outln!(
            "{name:<5} {n_sub:>9} {rust_raw:>22.1} {:>22} {:>12} {:>22}",
            python_raw.map_or("—".to_owned(), |p| format!("{p:.1}")),
            python_raw.map_or("—".to_owned(), |p| format!("{:.2}×", rust_raw / p)),
            episode_rate.map_or("—".to_owned(), |r| format!("{r:.1}")),
        );
    }
    if let Some(note) = python_note {
        outln!("note: {note}");
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(ExitCode::SUCCESS)
}

/// The twin grasps of `names` (all built-in objects when empty), the plates read from rendered tip
/// views when `rendered`, else as the true press depth plus noise σ `noise_um`.
pub fn twin_grasps(
    names: &[String],
    policy: fingereye_control::StopPolicy,
    noise_um: f64,
    rendered: bool,
    seed: u64,
) -> Result<Vec<fingereye_sim::grasp::TwinGrasp>> {
    use fingereye_sim::grasp::{builtin_objects, grasp_object, GraspSensing};
    anyhow::ensure!(
        noise_um >= 0.0 && noise_um.is_finite(),
        "--noise-um must be ≥ 0, got {noise_um}"
    );
    let presets = fingereye_sense::OnsetPresets::builtin();
    let all = builtin_objects();
    let chosen: Vec<_> = if names.is_empty() {
        all
    } else {
        names
            .iter()
            .map(|n| {
                all.iter()
                    .find(|o| &o.preset == n)
                    .cloned()
                    .with_context(|| {
                        format!(
                            "no twin object {n:?}; objects: {}",
                            all.iter()
                                .map(|o| o.preset.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        )
                    })
            })
            .collect::<Result<_>>()?
    };
    chosen
        .iter()
        .map(|o| {
            let preset = presets.get(&o.preset)?;
            Ok(grasp_object(
                &hand(None)?,
                o,
                preset,
                policy,
                fingereye_control::StopHold::default(),
                if rendered {
                    GraspSensing::Rendered
                } else {
                    GraspSensing::Truth {
                        noise_m: noise_um * 1e-6,
                    }
                },
                seed,
            )?)
        })
        .collect()
}

/// Prints twin grasps as a table.
pub fn print_twin_grasps(runs: &[fingereye_sim::grasp::TwinGrasp]) -> Result<()> {
    outln!(
        "{:<11} {:>7} {:>12} {:>23} {:>23} {:>14} {:>14} {:<7} {:>6} {:>9}",
        "object",
        "thr mm",
        "frames × ms",
        "thumb touch/cross/stop",
        "index touch/cross/stop",
        "thumb peak mN",
        "index peak mN",
        "outcome",
        "broke",
        "rose mm"
    );
    for g in runs {
        let preset = fingereye_sense::OnsetPresets::builtin();
        let p = preset.get(&g.object.preset)?;
        // The first tick that could see the touch, the frame the press depth first reached the
        // threshold, and the frame the finger stopped at.
        let stop = |m: usize| {
            g.report
                .fingers
                .iter()
                .find(|f| f.module == Some(m))
                .map_or("-".to_owned(), |f| {
                    format!(
                        "{} / {} / {}",
                        g.touch_tick[m].map_or("-".to_owned(), |t| t.to_string()),
                        crossing(f, p.threshold_mm * 1e-3),
                        f.stop_frame.map_or("-".to_owned(), |s| s.to_string())
                    )
                })
        };
        outln!(
            "{:<11} {:>7.3} {:>12} {:>23} {:>23} {:>14.1} {:>14.1} {:<7} {:>6} {:>9.1}",
            g.object.preset,
            p.threshold_mm,
            format!(
                "{} × {:.0}",
                p.total_frames,
                g.object.frame_period_s(p.control_dt_s) * 1e3
            ),
            stop(0),
            stop(1),
            g.peak_force_n[0] * 1e3,
            g.peak_force_n[1] * 1e3,
            g.report.outcome.to_string(),
            if g.broken { "yes" } else { "no" },
            g.object_rise_m * 1e3
        );
    }
    Ok(())
}

/// The paper's Fig. 4 for the twin's grasps: per object, each sensed finger's press depth (−δz, µm)
/// against the control frame, with the object's threshold and each finger's stop frame; one panel per
/// object on one sheet.
pub fn twin_grasp_figure(runs: &[fingereye_sim::grasp::TwinGrasp]) -> Result<image::RgbImage> {
    use crate::plot::{contact_sheet, line_plot, Series};
    use plotters::style::RGBColor;
    let presets = fingereye_sense::OnsetPresets::builtin();
    let colors = [RGBColor(31, 119, 180), RGBColor(214, 39, 40)];
    let mut panels = Vec::new();
    for g in runs {
        let p = presets.get(&g.object.preset)?;
        let sensed: Vec<_> = g
            .report
            .fingers
            .iter()
            .filter(|f| f.module.is_some())
            .collect();
        let ticks = sensed.first().map_or(0, |f| f.press_depth_m.len());
        let mut series: Vec<Series<'_>> = sensed
            .iter()
            .enumerate()
            .map(|(i, f)| Series {
                label: &f.name,
                points: f
                    .press_depth_m
                    .iter()
                    .enumerate()
                    .map(|(k, d)| (k as f64, d * 1e6))
                    .collect(),
                color: colors[i % colors.len()],
                markers: false,
            })
            .collect();
        series.push(Series {
            label: "threshold",
            points: vec![
                (0.0, p.threshold_mm * 1e3),
                (ticks as f64, p.threshold_mm * 1e3),
            ],
            color: RGBColor(90, 90, 90),
            markers: false,
        });
        let stops: Vec<String> = sensed
            .iter()
            .map(|f| {
                format!(
                    "{} {}",
                    f.name,
                    f.stop_frame.map_or("-".to_owned(), |s| s.to_string())
                )
            })
            .collect();
        panels.push(line_plot(
            &format!(
                "{}: Δz against frame (stops: {})",
                g.object.preset,
                stops.join(", ")
            ),
            &format!(
                "control frame ({:.0} ms)",
                g.object.frame_period_s(p.control_dt_s) * 1e3
            ),
            "press depth −δz (µm)",
            &series,
            (720, 440),
        )?);
    }
    Ok(contact_sheet(&panels, 2))
}

/// The first control frame at which a finger's press depth reaches `threshold_m`.
fn crossing(f: &fingereye_control::FingerReport, threshold_m: f64) -> String {
    f.press_depth_m
        .iter()
        .position(|&d| d >= threshold_m)
        .map_or("-".to_owned(), |k| k.to_string())
}

/// Runs `fingereye sim grasp`.
pub fn grasp(args: &SimGraspArgs) -> Result<ExitCode> {
    let readings = if args.rendered {
        "the sensing pipeline on rendered 640 × 480 tip views".to_owned()
    } else {
        format!("the true press depth with {} µm noise", args.noise_um)
    };
    outln!(
        "sim grasp: the delicate-grasp controller on the twin ({} policy), thumb and index FingerEyes read as {readings}",
        fingereye_control::StopPolicy::from(args.policy),
    );
    for o in fingereye_sim::grasp::builtin_objects() {
        if args.objects.is_empty() || args.objects.contains(&o.preset) {
            outln!("  {}", o.description);
        }
    }
    let runs = twin_grasps(
        &args.objects,
        args.policy.into(),
        args.noise_um,
        args.rendered,
        args.seed,
    )?;
    print_twin_grasps(&runs)?;
    if let Some(path) = &args.plot {
        crate::plot::save_png(&twin_grasp_figure(&runs)?, path)?;
        outln!("wrote {}", path.display());
    }
    if args.json {
        outln!(
            "{}",
            serde_json::to_string(&runs).context("encoding the results")?
        );
    }
    let ok = runs
        .iter()
        .all(|g| !g.broken && g.report.outcome == fingereye_control::GraspOutcome::Lifted);
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
