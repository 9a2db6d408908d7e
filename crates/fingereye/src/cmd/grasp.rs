//! `fingereye grasp`: the delicate-grasp controller (contact-onset stop and lift) in real time against
//! the simulated world, with an object preset.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use fingereye_control::sim::{SimConfig, SimFinger, SimFingerState, SimObject, SimWorld};
use fingereye_control::{
    DelicateGrasp, DelicateGraspConfig, GraspOutcome, GraspReport, LoopStats, MonotonicClock,
    StopPolicy,
};
use fingereye_sense::{ObjectPreset, OnsetPresets};

/// LEAP hand joints: index 0–3, middle 4–7, ring 8–11, thumb 12–15.
const JOINTS: usize = 16;
/// The authors' delicate-grasp poses, in LEAP motor order (`research/reference-impl.md` §3).
const INITIAL: [f64; JOINTS] = fingereye_sim::grasp::AUTHORS_INITIAL;
/// See [`INITIAL`].
const TARGET: [f64; JOINTS] = fingereye_sim::grasp::AUTHORS_TARGET;
/// Simulated tip travel per radian of finger joint motion, m/rad (about a LEAP finger's length).
const LEVER_ARM_M: f64 = 0.05;
/// Where along its full travel each sensed finger meets the object (thumb, index): the target pose
/// closes past the object, as in the authors' setup.
const CONTACT_FRACTION: [f64; 2] = [0.85, 0.9];
/// Tip stiffness of the position-controlled LEAP finger in the simulation, N/m (an assumption; the
/// authors' kP = 200 in Dynamixel units is not calibrated in N/m).
const HAND_STIFFNESS_N_PER_M: f64 = 200.0;

/// Stop policy on the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PolicyArg {
    /// Each sensed finger stops at its own onset.
    PerFinger,
    /// The first onset stops the hand.
    Any,
    /// Close until every sensed finger has onset (the authors' rule).
    All,
}

impl From<PolicyArg> for StopPolicy {
    fn from(p: PolicyArg) -> Self {
        match p {
            PolicyArg::PerFinger => Self::PerFinger,
            PolicyArg::Any => Self::Any,
            PolicyArg::All => Self::All,
        }
    }
}

/// Arguments of `fingereye grasp`.
#[derive(Debug, clap::Args)]
pub struct GraspArgs {
    /// Object preset (`--list` shows them).
    #[arg(long, default_value = "grape")]
    pub object: String,
    /// Preset TOML merged over the built-in ones: `[[object]]` entries replace built-ins of the same
    /// name as a whole, new names are added.
    #[arg(long, value_name = "FILE")]
    pub presets: Option<PathBuf>,
    /// When fingers stop.
    #[arg(long, value_enum, default_value = "per-finger")]
    pub policy: PolicyArg,
    /// σ of the simulated press-depth noise, µm.
    #[arg(long, default_value_t = 0.3)]
    pub noise_um: f64,
    /// Simulated object stiffness, N/m.
    #[arg(long, default_value_t = 300.0)]
    pub stiffness: f64,
    /// Force above which the simulated object breaks, N.
    #[arg(long, default_value_t = 1.0)]
    pub break_force: f64,
    /// Seed of the simulated noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also print the whole result as one JSON object on the last line.
    #[arg(long)]
    pub json: bool,
    /// Run on a rig (RIG.toml: its LEAP Hand, xArm and FingerEye modules; `[fake]` for the fakes)
    /// instead of the simulation.
    #[arg(long, value_name = "RIG.toml")]
    pub config: Option<PathBuf>,
    /// Print the preset table and exit.
    #[arg(long)]
    pub list: bool,
}

/// Runs `fingereye grasp`. Exit code 0 when the object was lifted unbroken, 1 when it was not
/// (no contact, partial contact, or broken); controller errors are fatal.
pub fn run(args: &GraspArgs) -> Result<ExitCode> {
    let presets = OnsetPresets::builtin_with_overrides(args.presets.as_deref())?;
    if args.list {
        outln!("name          label                threshold_mm  frames  dt_s   debounce  hysteresis_mm");
        for p in &presets.objects {
            outln!(
                "{:<13} {:<20} {:>12.3}  {:>6}  {:.3}  {:>8}  {:>13.3}",
                p.name,
                p.label,
                p.threshold_mm,
                p.total_frames,
                p.control_dt_s,
                p.debounce_frames,
                p.hysteresis_mm
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    let preset = presets.get(&args.object)?;
    if let Some(config) = &args.config {
        let report = match crate::cmd::hw::grasp_on_rig(config, preset, args.policy.into()) {
            Ok(r) => r,
            Err(e) => return crate::cmd::hw::stopped_or("grasp", e),
        };
        outln!(
            "{}: {:?} ({} closing ticks, lifted {:.1} mm)",
            preset.name,
            report.outcome,
            report.closing_ticks,
            report.lift_distance_m * 1e3
        );
        for f in &report.fingers {
            outln!(
                "  {}: {}; press at detection {}, max {}",
                f.name,
                f.stop_frame
                    .map_or("no onset".to_string(), |k| format!("stopped at frame {k}")),
                f.press_depth_at_detection_m
                    .map_or("—".into(), |d| format!("{:.3} mm", d * 1e3)),
                f.max_press_depth_m
                    .map_or("—".into(), |d| format!("{:.3} mm", d * 1e3)),
            );
        }
        if args.json {
            outln!(
                "{}",
                serde_json::json!({
                    "object": preset.name,
                    "outcome": format!("{:?}", report.outcome),
                    "fingers": report.fingers.iter().map(|f| serde_json::json!({
                        "name": f.name, "stop_frame": f.stop_frame,
                        "press_depth_at_detection_m": f.press_depth_at_detection_m,
                    })).collect::<Vec<_>>(),
                })
            );
        }
        return Ok(if report.outcome == GraspOutcome::Lifted {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        });
    }
    let scene = GraspScene {
        policy: args.policy.into(),
        noise_um: args.noise_um,
        stiffness_n_per_m: args.stiffness,
        break_force_n: args.break_force,
        seed: args.seed,
    };
    let run = simulate(preset, &scene)?;
    print_run(&run)?;
    if args.json {
        outln!(
            "{}",
            serde_json::to_string(&run.to_json()).context("serialising the report")?
        );
    }
    Ok(
        if run.report.outcome == GraspOutcome::Lifted && !run.broken {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(1)
        },
    )
}

/// The simulated scene around the controller.
#[derive(Clone, Debug, PartialEq)]
pub struct GraspScene {
    /// When fingers stop.
    pub policy: StopPolicy,
    /// σ of the simulated press-depth noise, µm.
    pub noise_um: f64,
    /// Object stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Force above which the object breaks, N.
    pub break_force_n: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for GraspScene {
    fn default() -> Self {
        Self {
            policy: StopPolicy::PerFinger,
            noise_um: 0.3,
            stiffness_n_per_m: 300.0,
            break_force_n: 1.0,
            seed: 1,
        }
    }
}

/// One simulated grasp: the controller's report and the simulated world's truth per finger.
#[derive(Clone, Debug)]
pub struct GraspRun {
    /// The object preset.
    pub preset: ObjectPreset,
    /// The scene.
    pub scene: GraspScene,
    /// The controller's report.
    pub report: GraspReport,
    /// Per finger (report order): the true crossing frame of the threshold (sensed fingers).
    pub crossing: Vec<Option<u32>>,
    /// Per finger: the simulated plate and contact state at the end.
    pub fingers: Vec<SimFingerState>,
    /// Whether any object broke.
    pub broken: bool,
    /// Largest contact force seen, N.
    pub max_force_n: f64,
}

impl GraspRun {
    /// The run as one JSON object.
    pub fn to_json(&self) -> serde_json::Value {
        let sim_fingers: Vec<_> = self
            .fingers
            .iter()
            .enumerate()
            .map(|(fi, s)| {
                serde_json::json!({
                    "true_crossing_frame": self.crossing.get(fi).copied().flatten(),
                    "press_depth_at_stop_m": s.press_depth_m,
                    "force_at_stop_n": s.force_n,
                    "max_force_n": s.max_force_n,
                    "broken": s.broken,
                })
            })
            .collect();
        serde_json::json!({
            "object": self.preset,
            "report": self.report,
            "sim": { "fingers": sim_fingers, "any_broken": self.broken, "max_force_n": self.max_force_n },
        })
    }
}

/// Runs the controller in real time against the simulated LEAP hand: thumb and index sensed (modules
/// 0 and 1), each meeting an object near the end of its travel.
pub fn simulate(preset: &ObjectPreset, scene: &GraspScene) -> Result<GraspRun> {
    anyhow::ensure!(
        scene.noise_um >= 0.0 && scene.noise_um.is_finite(),
        "--noise-um must be ≥ 0, got {}",
        scene.noise_um
    );

    let sensed = [("thumb", 12..16), ("index", 0..4)];
    let fingers = fingereye_control::leap_fingers();
    let cfg = DelicateGraspConfig::new(
        INITIAL.to_vec(),
        TARGET.to_vec(),
        fingers,
        scene.policy,
        preset,
    );

    let mut sim = SimConfig::new(
        INITIAL.to_vec(),
        TARGET.to_vec(),
        cfg.fingers
            .iter()
            .map(|f| SimFinger {
                joints: f.joints.clone(),
                module: f.module,
                lever_arm_m: LEVER_ARM_M,
                object: None,
            })
            .collect(),
    );
    for (m, fraction) in CONTACT_FRACTION.iter().enumerate() {
        let full = sim.tip_travel_m(m, &TARGET);
        sim.fingers[m].object = Some(SimObject {
            contact_at_m: fraction * full,
            stiffness_n_per_m: scene.stiffness_n_per_m,
            break_force_n: scene.break_force_n,
        });
    }
    sim.hand_stiffness_n_per_m = Some(HAND_STIFFNESS_N_PER_M);
    sim.noise_sigma_m = scene.noise_um * 1e-6;
    sim.frame_period_s = cfg.control_dt_s;
    sim.seed = scene.seed;
    let threshold_m = preset.onset_config().threshold_m;
    let crossing: Vec<Option<u32>> = (0..sensed.len())
        .map(|m| sim.crossing_frame(m, threshold_m, cfg.total_frames))
        .collect();

    let controller = DelicateGrasp::new(cfg).context("setting up the grasp")?;
    let mut clock = MonotonicClock::new();
    let world = SimWorld::new(sim, Box::new(clock)).context("setting up the simulated world")?;
    let report = controller
        .run(
            &mut world.hand(),
            &mut world.arm(),
            &mut world.stream(),
            &mut clock,
        )
        .context("running the delicate grasp")?;

    let fingers = (0..report.fingers.len())
        .map(|fi| world.finger(fi))
        .collect();
    Ok(GraspRun {
        preset: preset.clone(),
        scene: scene.clone(),
        report,
        crossing,
        fingers,
        broken: world.any_broken(),
        max_force_n: world.max_force_n(),
    })
}

/// Prints a run: the scene, a row per finger, the outcome and the loop statistics.
pub fn print_run(run: &GraspRun) -> Result<()> {
    let (preset, scene, report, crossing) = (&run.preset, &run.scene, &run.report, &run.crossing);
    outln!(
        "grasp `{}` ({}): threshold {:.3} mm, {} frames × {:.0} ms, policy {}; simulated \
         (noise {:.2} µm, object {} N/m breaking at {} N, seed {})",
        preset.name,
        preset.label,
        preset.threshold_mm,
        preset.total_frames,
        preset.control_dt_s * 1e3,
        scene.policy,
        scene.noise_um,
        scene.stiffness_n_per_m,
        scene.break_force_n,
        scene.seed
    );
    outln!("finger  module  true-crossing  stop-frame  onset-ms  depth-at-stop-um  force-at-stop-mN  max-force-mN  broken");
    let opt = |v: Option<String>| v.unwrap_or_else(|| "-".into());
    for (fi, f) in report.fingers.iter().enumerate() {
        let s = &run.fingers[fi];
        outln!(
            "{:<7} {:>6}  {:>13}  {:>10}  {:>8}  {:>16.1}  {:>16.1}  {:>12.1}  {}",
            f.name,
            opt(f.module.map(|m| m.to_string())),
            opt(crossing.get(fi).copied().flatten().map(|c| c.to_string())),
            opt(f.stop_frame.map(|s| s.to_string())),
            opt(f
                .onset
                .map(|o| format!("{:.1}", o.timestamp_ns as f64 * 1e-6))),
            s.press_depth_m * 1e6,
            s.force_n * 1e3,
            s.max_force_n * 1e3,
            if s.broken { "yes" } else { "no" }
        );
    }
    let broken = run.broken;
    outln!(
        "outcome: {}, lifted {:.1} mm; object broken: {}",
        report.outcome,
        report.lift_distance_m * 1e3,
        if broken { "yes" } else { "no" }
    );
    let stats = |name: &str, s: &LoopStats| -> Result<()> {
        outln!(
            "{name} loop: {} ticks of {:.0} ms, {} overruns, {} skipped; lateness mean {:.3} / p50 {:.3} / \
             p95 {:.3} / max {:.3} ms; work mean {:.3} / max {:.3} ms",
            s.ticks,
            s.period_s * 1e3,
            s.overruns,
            s.skipped_ticks,
            s.lateness_mean_s * 1e3,
            s.lateness_p50_s * 1e3,
            s.lateness_p95_s * 1e3,
            s.lateness_max_s * 1e3,
            s.work_mean_s * 1e3,
            s.work_max_s * 1e3
        );
        Ok(())
    };
    stats("closing", &report.closing_stats)?;
    if let Some(l) = &report.lift_stats {
        stats("lift", l)?;
    }
    Ok(())
}
