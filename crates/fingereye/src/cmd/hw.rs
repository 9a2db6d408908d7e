//! The real-rig commands (also runnable on the built-in fakes with `[fake]` in the rig file):
//! `record`, `deploy`, `teleop leader`, `sense --live`, `grasp --config` and `bench sense-live`.

use std::io::BufRead as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Sender};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use fingereye_control::{DeviceError, Hand};
use fingereye_data::Dataset;
use fingereye_episode::checkpoint::CheckpointSource;
use fingereye_episode::rig::{
    rig_dataset_spec, rig_joint_layout, run_realtime, LeaderSource, LoopCommand, LoopSummary,
    RigDevices, RigEnv,
};
use fingereye_episode::ActionSource;
use fingereye_hw::dxl::fake::FakeBus;
use fingereye_hw::dxl::leap::{LeapConfig, LeapHand};
use fingereye_hw::fake_rig::FakeRigOptions;
use fingereye_hw::record::{FollowerArm, TeleopActions};
use fingereye_hw::rig::{RigConfig, RigStreams};
use fingereye_hw::sensing_service::{ModuleStats, SensingService};
use fingereye_hw::teleop::{LeaderClient, LeaderDevices, LeaderServer, TeleopConfig};
use fingereye_hw::xarm::client::Mode;
use fingereye_hw::xarm::XArm;

/// Arguments of `fingereye record`.
#[derive(Debug, clap::Args)]
pub struct RecordArgs {
    /// Rig configuration TOML (cameras, modules, hand, arm, teleop link, loop); `[fake]` runs on fakes.
    #[arg(long, value_name = "RIG.toml")]
    pub config: PathBuf,
    /// Task name stored in the dataset (e.g. `coin`).
    #[arg(long)]
    pub task: String,
    /// The dataset folder (created, or appended to when it exists).
    #[arg(long, value_name = "DATASET")]
    pub out: PathBuf,
    /// Record this many episodes automatically (each `--episode-s` long) instead of reading keys.
    #[arg(long)]
    pub episodes: Option<u32>,
    /// Length of each automatic episode, s.
    #[arg(long, default_value_t = 10.0)]
    pub episode_s: f64,
    /// Print the loop summary as JSON on the last line.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `fingereye deploy`.
#[derive(Debug, clap::Args)]
pub struct DeployArgs {
    /// The trained policy (a run folder or one of its checkpoints).
    #[arg(long, value_name = "RUN")]
    pub checkpoint: PathBuf,
    /// Rig configuration TOML.
    #[arg(long, value_name = "RIG.toml")]
    pub config: PathBuf,
    /// Run for this long, s (otherwise until `q` + Enter).
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Also record the rollout into this dataset.
    #[arg(long, value_name = "DATASET")]
    pub record: Option<PathBuf>,
    /// The backbone the policy's summaries came from (default: the built-in EfficientNet-Lite0).
    #[arg(long, value_name = "MODEL.onnx")]
    pub backbone: Option<PathBuf>,
    /// Compute device: `flex` (CPU, default); `wgpu`, `cuda[:N]`, `tch`, `tch-cuda[:N]` in builds with the
    /// matching `policy-*` feature.
    #[arg(long, default_value = "flex")]
    pub device: String,
}

/// Arguments of `fingereye teleop`.
#[derive(Debug, clap::Args)]
pub struct TeleopArgs {
    /// Which side.
    #[command(subcommand)]
    pub role: TeleopRole,
}

/// The teleoperation roles.
#[derive(Debug, clap::Subcommand)]
pub enum TeleopRole {
    /// Serve the leader hand (and arm) over the authors' ZeroMQ protocol.
    Leader(TeleopLeaderArgs),
}

/// Arguments of `fingereye teleop leader`.
#[derive(Debug, clap::Args)]
pub struct TeleopLeaderArgs {
    /// Rig configuration TOML (its `[leader]` and `[teleop]`).
    #[arg(long, value_name = "RIG.toml")]
    pub config: PathBuf,
    /// Endpoint to bind (default: the config's, which is loopback unless set; `tcp://*:5557` serves
    /// the network like the authors' leader).
    #[arg(long)]
    pub bind: Option<String>,
    /// Serve for this long, s (otherwise until killed).
    #[arg(long)]
    pub seconds: Option<f64>,
}

/// Arguments of `fingereye bench sense-live`.
#[derive(Debug, clap::Args)]
pub struct BenchSenseLiveArgs {
    /// FingerEye modules (fake stereo cameras replaying rendered plates).
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..=4))]
    pub modules: u32,
    /// Camera rate, Hz.
    #[arg(long, default_value_t = 25.0)]
    pub fps: f64,
    /// Measured time, s (after the tare).
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Print the figures as JSON on the last line.
    #[arg(long)]
    pub json: bool,
}

fn load_rig(path: &Path) -> Result<RigConfig> {
    RigConfig::load(path).map_err(anyhow::Error::from)
}

/// Waits until every module of `sensing` reports a tared, valid pose (or `timeout` passes).
fn wait_for_tare(sensing: &SensingService, timeout: Duration) -> Result<()> {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        stop_requested()?;
        let n = sensing.module_names().len();
        if (0..n).all(|i| sensing.reading(i).is_some_and(|r| r.tared)) {
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let missing: Vec<String> = sensing
        .module_names()
        .iter()
        .enumerate()
        .filter(|(i, _)| !sensing.reading(*i).is_some_and(|r| r.tared))
        .map(|(i, m)| {
            format!(
                "{m} ({})",
                sensing
                    .last_error(i)
                    .unwrap_or_else(|| "no valid pose yet".into())
            )
        })
        .collect();
    bail!(
        "no tare within {:.0} s for module(s): {}; keep the plates free of contact and check the cameras",
        timeout.as_secs_f64(),
        missing.join(", ")
    )
}

/// An error once a stop signal or a panicked thread asked the process to stop (once the handlers of
/// [`fingereye_hw::safety::install`] are in; before that a signal ends the process itself).
fn stop_requested() -> Result<()> {
    match fingereye_hw::safety::stop_cause() {
        Some(cause) => bail!("stop requested: {cause}"),
        None => Ok(()),
    }
}

/// Why cameras are not streaming, one clause per disconnected camera (empty when all stream).
fn camera_problems(streams: &RigStreams) -> String {
    streams
        .feeds
        .iter()
        .map(|f| f.stream.status())
        .filter(|st| !st.connected)
        .map(|st| {
            st.last_error
                .unwrap_or_else(|| format!("camera {:?} is not streaming", st.name))
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The follower devices of a rig: the fake's or the configured real ones.
struct Follower {
    hand: Box<dyn Hand + Send>,
    arm: Option<XArm>,
}

fn follower(cfg: &RigConfig, streams: &RigStreams) -> Result<Follower> {
    if let Some(f) = &streams.fake {
        return Ok(Follower {
            hand: Box::new(f.follower_hand()?),
            arm: f.follower_arm()?,
        });
    }
    let mut hand = LeapHand::open(cfg.leap.clone()).context("opening the follower LEAP Hand")?;
    hand.initialize()
        .context("initialising the follower LEAP Hand")?;
    let arm = match &cfg.xarm {
        Some(x) => {
            let mut arm = XArm::connect(x.clone()).context("connecting to the follower xArm")?;
            arm.prepare(Mode::Servo)
                .context("putting the follower xArm in joint servo mode")?;
            Some(arm)
        }
        None => None,
    };
    Ok(Follower {
        hand: Box::new(hand),
        arm,
    })
}

/// Moves a fake leader hand in a slow cycle, as an operator would (fake rigs only).
pub(crate) fn fake_operator(bus: FakeBus, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let cfg = LeapConfig::default();
        let t0 = Instant::now();
        while !stop.load(Ordering::Relaxed) {
            let t = t0.elapsed().as_secs_f64();
            let mut q = [0.0; 16];
            q[1] = 0.5 + 0.3 * (0.8 * t).sin();
            q[2] = 0.2 + 0.1 * (0.8 * t).cos();
            q[12] = 1.0 + 0.2 * (0.5 * t).sin();
            q[13] = 0.1;
            {
                let mut st = bus.state();
                for (id, &qi) in q.iter().enumerate() {
                    st.set_present_ticks(id as u8, cfg.to_ticks(qi));
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    })
}

/// Reads episode keys from stdin: `s` start, `w` save, `d` discard, `q` quit.
fn key_commands(tx: Sender<LoopCommand>) {
    std::thread::spawn(move || {
        let stdin = std::io::stdin();
        for line in stdin.lock().lines() {
            let Ok(line) = line else { break };
            let cmd = match line.trim() {
                "s" | "start" => LoopCommand::Start,
                "w" | "save" => LoopCommand::Save,
                "d" | "discard" => LoopCommand::Discard,
                "q" | "quit" => LoopCommand::Stop,
                "" => continue,
                other => {
                    eprintln!("unknown key {other:?}: s start, w save, d discard, q quit");
                    continue;
                }
            };
            if tx.send(cmd).is_err() {
                return;
            }
        }
        // End of input: stop, so a piped session ends cleanly.
        let _ = tx.send(LoopCommand::Stop);
    });
}

/// Sends `n` automatic episodes of `episode_s` each, then Stop.
pub(crate) fn auto_commands(tx: Sender<LoopCommand>, n: u32, episode_s: f64) {
    std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        for _ in 0..n {
            if tx.send(LoopCommand::Start).is_err() {
                return;
            }
            std::thread::sleep(Duration::from_secs_f64(episode_s));
            if tx.send(LoopCommand::Save).is_err() {
                return;
            }
            std::thread::sleep(Duration::from_millis(300));
        }
        let _ = tx.send(LoopCommand::Stop);
    });
}

pub(crate) fn print_loop_summary(s: &LoopSummary) -> Result<()> {
    outln!(
        "loop: {} ticks, {} steps recorded, rejected: {} stale camera, {} skew, {} no action; {} overruns",
        s.ticks,
        s.recorded,
        s.rejected_stale_camera,
        s.rejected_skew,
        s.rejected_no_action,
        s.overruns
    );
    outln!(
        "jitter (tick lateness): median {:.2} ms, p99 {:.2} ms, max {:.2} ms; skew (oldest stream at the tick): median {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        s.jitter.median_s * 1e3,
        s.jitter.p99_s * 1e3,
        s.jitter.max_s * 1e3,
        s.skew.median_s * 1e3,
        s.skew.p99_s * 1e3,
        s.skew.max_s * 1e3
    );
    for e in &s.episodes {
        outln!(
            "episode {}: {} frames, {} drop events ({} frames), max interval {:.0} ms",
            e.index,
            e.end - e.start,
            e.drop_events,
            e.dropped_frames,
            e.max_interval_ns as f64 * 1e-6
        );
    }
    if s.discarded > 0 {
        outln!("{} episode(s) discarded", s.discarded);
    }
    Ok(())
}

pub(crate) fn print_sensing_stats(stats: &[ModuleStats]) -> Result<()> {
    for m in stats {
        outln!(
            "module {}: {} frames ({} valid, {} dropped by the camera); capture-to-reading latency median {:.1} ms, p99 {:.1} ms; pipeline median {:.1} ms, p99 {:.1} ms",
            m.name,
            m.frames,
            m.valid,
            m.camera_dropped,
            m.latency_median_s * 1e3,
            m.latency_p99_s * 1e3,
            m.processing_median_s * 1e3,
            m.processing_p99_s * 1e3
        );
    }
    Ok(())
}

/// Opens `path` for appending when it exists, or creates it with `spec`.
fn open_or_create(path: &Path, spec: &fingereye_data::DatasetSpec) -> Result<Dataset> {
    if path.exists() {
        let ds = Dataset::open(path).with_context(|| format!("opening {}", path.display()))?;
        if ds.spec().arrays != spec.arrays || ds.spec().cameras != spec.cameras {
            bail!(
                "{} was recorded with another rig layout (cameras or arrays differ); record into a new folder",
                path.display()
            );
        }
        Ok(ds)
    } else {
        Dataset::create(path, spec).with_context(|| format!("creating {}", path.display()))
    }
}

/// Runs the shared loop on a rig with `actions`; records into `out` when given.
pub(crate) fn run_loop(
    cfg: &RigConfig,
    streams: &RigStreams,
    task: &str,
    out: Option<&Path>,
    actions: &mut dyn ActionSource,
    commands: std::sync::mpsc::Receiver<LoopCommand>,
    max_ticks: Option<u64>,
) -> Result<LoopSummary> {
    let sensing = streams.sensing();
    if let Some(s) = sensing {
        outln!(
            "waiting for the tare of {} module(s)…",
            s.module_names().len()
        );
        wait_for_tare(s, Duration::from_secs(30)).map_err(|e| {
            let cams = camera_problems(streams);
            if cams.is_empty() {
                e
            } else {
                e.context(format!("cameras: {cams}"))
            }
        })?;
    }
    let Follower { mut hand, mut arm } = follower(cfg, streams)?;
    let modules = streams.module_names();
    let joints = rig_joint_layout(
        &*hand,
        arm.as_ref()
            .map(|a| a as &dyn fingereye_hw::record::FollowerArm),
    );
    let mut ds = match out {
        Some(p) => {
            let spec = rig_dataset_spec(task, &cfg.record, &streams.feeds, &modules, &joints)?;
            Some(open_or_create(p, &spec)?)
        }
        None => None,
    };
    let mut env = RigEnv::new(
        task,
        cfg.record.clone(),
        RigDevices {
            feeds: streams.feeds.clone(),
            sensing,
            hand: hand.as_mut(),
            arm: arm.as_mut().map(|a| a as &mut dyn FollowerArm),
        },
    )?;
    let summary = run_realtime(&mut env, actions, ds.as_mut(), &commands, max_ticks)?;
    Ok(summary)
}

/// `fingereye record`.
pub fn record(args: &RecordArgs) -> Result<ExitCode> {
    let cfg = load_rig(&args.config)?;
    fingereye_hw::safety::install().context("installing the stop-signal handlers")?;
    anyhow::ensure!(
        args.episode_s > 0.0 && args.episode_s.is_finite(),
        "--episode-s must be positive"
    );
    let streams = RigStreams::start(&cfg)?;
    let stop = Arc::new(AtomicBool::new(false));
    let operator = streams
        .fake
        .as_ref()
        .map(|f| fake_operator(f.leader_bus.clone(), stop.clone()));
    let mut actions = LeaderSource(match &streams.fake {
        Some(f) => f.teleop_actions()?,
        None => TeleopActions {
            client: LeaderClient::connect(&zmq::Context::new(), cfg.teleop.clone())?,
            with_arm: cfg.xarm.is_some() && cfg.leader.xarm.is_some(),
        },
    });
    let (tx, rx) = channel();
    match args.episodes {
        Some(n) => auto_commands(tx, n, args.episode_s),
        None => {
            outln!("keys (then Enter): s start an episode, w save it, d discard it, q quit");
            key_commands(tx);
        }
    }
    let summary = run_loop(
        &cfg,
        &streams,
        &args.task,
        Some(&args.out),
        &mut actions,
        rx,
        None,
    );
    stop.store(true, Ordering::Relaxed);
    if let Some(t) = operator {
        let _ = t.join();
    }
    report_fake_follower(&streams)?;
    let summary = match summary {
        Ok(s) => s,
        Err(e) => return stopped_or("recording", e),
    };
    print_loop_summary(&summary)?;
    if let Some(s) = streams.sensing() {
        print_sensing_stats(&s.stats())?;
    }
    outln!("dataset: {}", args.out.display());
    if args.json {
        outln!("{}", serde_json::to_string(&summary)?);
    }
    if let Some(why) = &summary.ended_by {
        let kept = match cfg.record.on_fault {
            fingereye_hw::record::OpenEpisode::Commit => "saved",
            fingereye_hw::record::OpenEpisode::Discard => "discarded",
        };
        eprintln!("error: recording stopped: {why} (the open episode was {kept})");
        return Ok(stopped_exit_code());
    }
    Ok(ExitCode::SUCCESS)
}

/// A hardware command (`what`) that ended in an error: when a stop signal or a panic asked for the
/// stop, its line and exit code (the guards have left the rig safe by now), else the error.
pub(crate) fn stopped_or(what: &str, err: anyhow::Error) -> Result<ExitCode> {
    match fingereye_hw::safety::stop_cause() {
        Some(cause) => {
            eprintln!("error: {what} stopped: {cause} (the rig was left safe)");
            Ok(stopped_exit_code())
        }
        None => Err(err),
    }
}

/// 128 + the signal's number after a stop signal (as a shell reports a signalled process), else 1.
fn stopped_exit_code() -> ExitCode {
    ExitCode::from(fingereye_hw::safety::stop_cause().map_or(1, |c| c.exit_code()))
}

/// On a fake rig, what its follower arm and hand were told last (the loop has left them safe by now).
fn report_fake_follower(streams: &RigStreams) -> Result<()> {
    if let Some(f) = &streams.fake {
        outln!("fake follower at exit: {}", f.follower_state());
    }
    Ok(())
}

/// `fingereye deploy`.
pub fn deploy(args: &DeployArgs) -> Result<ExitCode> {
    let cfg = load_rig(&args.config)?;
    fingereye_hw::safety::install().context("installing the stop-signal handlers")?;
    let device = fingereye_policy::device::by_name(&args.device)?;
    let mut actions =
        CheckpointSource::load(&args.checkpoint, args.backbone.as_deref(), &device)
            .with_context(|| format!("loading the policy {}", args.checkpoint.display()))?;
    let streams = RigStreams::start(&cfg)?;
    let (tx, rx) = channel();
    let max_ticks = args.seconds.map(|s| (s * cfg.record.rate_hz).ceil() as u64);
    if args.record.is_some() {
        let _ = tx.send(LoopCommand::Start);
    }
    if args.seconds.is_none() {
        outln!("q + Enter stops the policy");
        key_commands(tx);
    } else {
        // No keys: the loop runs to its tick limit (a closed command channel is not a stop).
        drop(tx);
    }
    let summary = run_loop(
        &cfg,
        &streams,
        "deploy",
        args.record.as_deref(),
        &mut actions,
        rx,
        max_ticks,
    );
    report_fake_follower(&streams)?;
    let summary = match summary {
        Ok(s) => s,
        Err(e) => return stopped_or("deployment", e),
    };
    print_loop_summary(&summary)?;
    print_policy_timing(&actions, &summary, cfg.record.rate_hz)?;
    if let Some(why) = &summary.ended_by {
        eprintln!("error: deployment stopped: {why}");
        return Ok(stopped_exit_code());
    }
    Ok(ExitCode::SUCCESS)
}

/// The policy's replanning time against the tick, and the ticks it overran.
fn print_policy_timing(actions: &CheckpointSource, s: &LoopSummary, rate_hz: f64) -> Result<()> {
    let lat = actions.policy_latency();
    let times = actions.stage_times();
    let backbone = times
        .iter()
        .find(|(n, _)| *n == "backbone")
        .map_or(0.0, |(_, t)| *t);
    let replans = lat.count.max(1) as f64;
    outln!(
        "policy: {} predictions (a replanning step every {} ticks); backbone {:.1} ms + policy median {:.1} ms (p90 {:.1} ms) per replanning step, \
         against a {:.0} ms tick; {} overrun(s) ({} per episode: {:?}), {} tick(s) whose work exceeded the period, work median {:.1} ms, max {:.1} ms",
        lat.count,
        actions.config().model.n_action_steps,
        backbone / replans * 1e3,
        lat.median_s * 1e3,
        lat.p90_s * 1e3,
        1e3 / rate_hz,
        s.overruns,
        if s.episode_overruns.is_empty() { "none recorded" } else { "recorded" },
        s.episode_overruns,
        s.long_ticks,
        s.work.median_s * 1e3,
        s.work.max_s * 1e3
    );
    Ok(())
}

/// `fingereye teleop leader`.
pub fn teleop(args: &TeleopArgs) -> Result<ExitCode> {
    let TeleopRole::Leader(args) = &args.role;
    let cfg = load_rig(&args.config)?;
    // The leader is passive (hand torque off, arm in manual mode) and stays so on every exit; the
    // handlers let a signal end the serving loop so the counters are printed and the sockets closed.
    fingereye_hw::safety::install().context("installing the stop-signal handlers")?;
    let mut tcfg: TeleopConfig = cfg.teleop.clone();
    tcfg.endpoint = args
        .bind
        .clone()
        .unwrap_or_else(|| "tcp://127.0.0.1:5557".into());
    let stop = Arc::new(AtomicBool::new(false));
    let (devices, operator) = if cfg.fake.is_some() {
        let bus = FakeBus::leap();
        let mut hand = LeapHand::new(
            bus.clone(),
            LeapConfig {
                timeout_ms: 5,
                ..LeapConfig::default()
            },
        )?;
        hand.set_torque(false)?;
        let op = fake_operator(bus, stop.clone());
        (
            LeaderDevices {
                hand: Box::new(hand),
                arm: None,
                on_init: None,
            },
            Some(op),
        )
    } else {
        let mut hand =
            LeapHand::open(cfg.leader.leap.clone()).context("opening the leader LEAP Hand")?;
        // A passive leader: torque off so the operator moves it freely.
        hand.set_torque(false)
            .context("turning the leader hand's torque off")?;
        let arm: Option<Box<dyn fingereye_hw::teleop::JointSource>> = match &cfg.leader.xarm {
            Some(x) => {
                let mut arm = XArm::connect(x.clone()).context("connecting to the leader xArm")?;
                // Manual (teach) mode, as the authors' leader: the operator moves it, we only read.
                arm.prepare(Mode::Manual)
                    .context("putting the leader xArm in manual mode")?;
                Some(Box::new(arm))
            }
            None => None,
        };
        (
            LeaderDevices {
                hand: Box::new(hand),
                arm,
                on_init: None,
            },
            None,
        )
    };
    let ctx = zmq::Context::new();
    let mut server = LeaderServer::bind(&ctx, tcfg, devices)?;
    outln!("leader serving on {}", server.endpoint());
    let t0 = Instant::now();
    while args.seconds.is_none_or(|s| t0.elapsed().as_secs_f64() < s)
        && fingereye_hw::safety::stop_cause().is_none()
    {
        server.serve_once()?;
    }
    stop.store(true, Ordering::Relaxed);
    if let Some(t) = operator {
        let _ = t.join();
    }
    let s = server.stats();
    outln!(
        "answered {} request(s), refused {} invalid, {} device error(s)",
        s.answered,
        s.refused,
        s.device_errors
    );
    if let Some(cause) = fingereye_hw::safety::stop_cause() {
        eprintln!("error: leader stopped: {cause} (the leader hand's torque is off)");
        return Ok(stopped_exit_code());
    }
    Ok(ExitCode::SUCCESS)
}

/// `fingereye sense --live`: a status line per module twice a second.
pub fn sense_live(config: &Path, seconds: Option<f64>, viz: Option<&str>) -> Result<ExitCode> {
    let cfg = load_rig(config)?;
    #[cfg(feature = "viz")]
    let mut live_viz = match viz {
        Some("viewer") => Some(crate::viz::LiveViz::open(crate::viz::VizTarget::Viewer)?),
        Some(path) => Some(crate::viz::LiveViz::open(crate::viz::VizTarget::File(
            Path::new(path),
        ))?),
        None => None,
    };
    #[cfg(not(feature = "viz"))]
    if viz.is_some() {
        bail!("--viz needs a build with the rerun viewer: cargo build --release -p fingereye --features viz");
    }
    let streams = RigStreams::start(&cfg)?;
    let sensing = streams
        .sensing()
        .context("the rig has no FingerEye modules")?;
    // The viewer also shows the hand's joints: read only (no initialisation, torque left as it is).
    #[cfg(feature = "viz")]
    let mut viz_hand: Option<Box<dyn Hand>> = match (&live_viz, &streams.fake) {
        (None, _) => None,
        (Some(_), Some(f)) => Some(Box::new(f.follower_hand()?)),
        (Some(_), None) => match LeapHand::open(cfg.leap.clone()) {
            Ok(h) => Some(Box::new(h)),
            Err(e) => {
                tracing::warn!("no joint states in the viewer: {e}");
                None
            }
        },
    };
    #[cfg(feature = "viz")]
    let mut viz_q = vec![0.0; viz_hand.as_ref().map_or(0, |h| h.joint_count())];
    let t0 = Instant::now();
    let mut ticks = 0u64;
    while seconds.is_none_or(|s| t0.elapsed().as_secs_f64() < s) {
        std::thread::sleep(Duration::from_millis(100));
        ticks += 1;
        #[cfg(feature = "viz")]
        if let Some(v) = live_viz.as_mut() {
            v.log_sensing(sensing)?;
            if let Some(h) = viz_hand.as_mut() {
                if h.read_positions(&mut viz_q).is_ok() {
                    v.log_joints(fingereye_hw::clock::monotonic_ns(), &viz_q)?;
                }
            }
        }
        if !ticks.is_multiple_of(5) {
            continue;
        }
        for (i, name) in sensing.module_names().iter().enumerate() {
            match sensing.reading(i) {
                Some(r) => {
                    let dl = r
                        .delta_l
                        .map(|d| d.as_array())
                        .map_or("ΔL —".to_string(), |d| {
                            format!(
                                "ΔL [{:+.1} {:+.1} {:+.1}] µm [{:+.2} {:+.2} {:+.2}] mrad",
                                d[0] * 1e6,
                                d[1] * 1e6,
                                d[2] * 1e6,
                                d[3] * 1e3,
                                d[4] * 1e3,
                                d[5] * 1e3
                            )
                        });
                    let w = r.wrench.map_or(String::new(), |w| {
                        format!(
                            " F [{:+.0} {:+.0} {:+.0}] mN",
                            w[0] * 1e3,
                            w[1] * 1e3,
                            w[2] * 1e3
                        )
                    });
                    outln!(
                        "{name}: frame {} {} {} tags {} {dl}{w} latency {:.1} ms",
                        r.seq,
                        if r.valid { "valid" } else { "INVALID" },
                        if r.tared { "" } else { "(taring)" },
                        r.tags_used,
                        r.latency_ns() as f64 * 1e-6
                    );
                }
                None => {
                    let why = sensing
                        .last_error(i)
                        .or_else(|| {
                            // Feeds list the modules' cameras first, in module order.
                            let st = streams.feeds.get(i)?.stream.status();
                            (!st.connected).then(|| st.last_error.unwrap_or_default())
                        })
                        .unwrap_or_default();
                    if why.is_empty() {
                        outln!("{name}: no frame yet");
                    } else {
                        outln!("{name}: no frame yet ({why})");
                    }
                }
            }
        }
    }
    print_sensing_stats(&sensing.stats())?;
    #[cfg(feature = "viz")]
    if let Some(v) = &live_viz {
        v.flush()?;
        if let Some(p) = viz.filter(|t| *t != "viewer") {
            outln!("rerun recording: {p} (open it with `rerun {p}`)");
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `fingereye bench sense-live`: per-module latency of the live sensing service with fake modules.
pub fn bench_sense_live(args: &BenchSenseLiveArgs) -> Result<ExitCode> {
    anyhow::ensure!(
        args.fps > 0.0 && args.fps <= 120.0 && args.seconds > 0.0,
        "--fps must be in (0, 120] and --seconds positive"
    );
    let mut opts = FakeRigOptions {
        fps: args.fps,
        ..FakeRigOptions::default()
    };
    let extra = ["middle", "ring"];
    while opts.modules.len() < args.modules as usize {
        let name = extra[opts.modules.len() - 2];
        opts.modules.push((name.into(), opts.modules[1].1.clone()));
    }
    opts.modules.truncate(args.modules as usize);
    outln!(
        "{} fake FingerEye module(s) at {} fps (rendered 640×480 tip eyes, MJPEG), one sensing thread each, on {} core(s)",
        opts.modules.len(),
        args.fps,
        std::thread::available_parallelism().map_or(1, |n| n.get())
    );
    let rig = fingereye_hw::fake_rig::FakeRig::start(&opts)?;
    let sensing = rig.sensing().context("sensing")?;
    wait_for_tare(sensing, Duration::from_secs(60))?;
    // Latency quantiles cover every frame since start (tare included); the frame rate is counted
    // over the measured window only.
    let before = sensing.stats();
    std::thread::sleep(Duration::from_secs_f64(args.seconds));
    let (_, stats) = rig.shutdown();
    print_sensing_stats(&stats)?;
    for (m, b) in stats.iter().zip(&before) {
        let got = m.frames - b.frames;
        outln!(
            "module {}: {got} frames in {:.0} s ({:.1} fps of {:.0})",
            m.name,
            args.seconds,
            got as f64 / args.seconds,
            args.fps
        );
    }
    if args.json {
        let v = serde_json::json!({
            "modules": stats.iter().map(|m| serde_json::json!({
                "name": m.name, "frames": m.frames, "valid": m.valid,
                "latency_median_s": m.latency_median_s, "latency_p99_s": m.latency_p99_s,
                "processing_median_s": m.processing_median_s, "processing_p99_s": m.processing_p99_s,
            })).collect::<Vec<_>>(),
            "fps": args.fps,
        });
        outln!("{v}");
    }
    Ok(ExitCode::SUCCESS)
}

/// `fingereye grasp --config RIG.toml`: the delicate-grasp controller on the rig's hand, arm and
/// FingerEye modules.
pub fn grasp_on_rig(
    config: &Path,
    preset: &fingereye_sense::ObjectPreset,
    policy: fingereye_control::StopPolicy,
) -> Result<fingereye_control::GraspReport> {
    let cfg = load_rig(config)?;
    fingereye_hw::safety::install().context("installing the stop-signal handlers")?;
    let streams = RigStreams::start(&cfg)?;
    let result = grasp_with_streams(&cfg, &streams, preset, policy);
    report_fake_follower(&streams)?;
    result
}

/// The delicate grasp on started streams; the follower is left safe by the guard however it ends.
fn grasp_with_streams(
    cfg: &RigConfig,
    streams: &RigStreams,
    preset: &fingereye_sense::ObjectPreset,
    policy: fingereye_control::StopPolicy,
) -> Result<fingereye_control::GraspReport> {
    use fingereye_control::{DelicateGrasp, DelicateGraspConfig, MonotonicClock, SafeFollower};
    let sensing = streams
        .sensing()
        .context("the rig has no FingerEye modules")?;
    wait_for_tare(sensing, Duration::from_secs(30))?;
    let Follower { mut hand, arm } = follower(cfg, streams)?;
    let mut arm = arm.context("the delicate grasp lifts with the arm: the rig needs an [xarm]")?;
    arm.prepare(Mode::CartesianVelocity)
        .context("putting the xArm in Cartesian velocity mode")?;
    let mut follower = SafeFollower::new(hand.as_mut(), &mut arm);
    let names = sensing.module_names().to_vec();
    let mut fingers = fingereye_control::leap_fingers();
    for f in &mut fingers {
        f.module = names.iter().position(|n| *n == f.name);
    }
    anyhow::ensure!(
        fingers.iter().any(|f| f.module.is_some()),
        "none of the rig's modules ({}) is on a LEAP finger (thumb, index, middle, ring)",
        names.join(", ")
    );
    let grasp_cfg = DelicateGraspConfig::new(
        fingereye_sim::grasp::AUTHORS_INITIAL.to_vec(),
        fingereye_sim::grasp::AUTHORS_TARGET.to_vec(),
        fingers,
        policy,
        preset,
    );
    let controller = DelicateGrasp::new(grasp_cfg).context("setting up the grasp")?;
    outln!("moving the hand to the grasp's initial pose…");
    move_hand_to(follower.hand, &fingereye_sim::grasp::AUTHORS_INITIAL, 2.0)
        .context("moving the hand to the grasp's initial pose")?;
    let mut stream = SensingStream(sensing);
    let mut clock = MonotonicClock::new();
    let report = controller
        .run(follower.hand, follower.arm, &mut stream, &mut clock)
        .context("running the delicate grasp on the rig")?;
    follower
        .make_safe()
        .context("leaving the follower safe after the grasp")?;
    Ok(report)
}

/// Moves the hand to `target` along a straight joint-space line over `duration_s` (50 Hz commands),
/// so a real hand never jumps.
fn move_hand_to(hand: &mut dyn Hand, target: &[f64], duration_s: f64) -> Result<()> {
    let mut q0 = vec![0.0; hand.joint_count()];
    hand.read_positions(&mut q0).context("reading the hand")?;
    anyhow::ensure!(
        q0.len() == target.len(),
        "the hand has {} joints, the pose {}",
        q0.len(),
        target.len()
    );
    let steps = (duration_s * 50.0).ceil().max(1.0) as usize;
    let mut q = q0.clone();
    for k in 1..=steps {
        stop_requested()?;
        let s = k as f64 / steps as f64;
        for ((qi, a), b) in q.iter_mut().zip(&q0).zip(target) {
            *qi = a + s * (b - a);
        }
        hand.command_positions(&q).context("commanding the hand")?;
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// The sensing service as the controller's plate stream (by reference).
struct SensingStream<'a>(&'a SensingService);

impl fingereye_control::PlateStream for SensingStream<'_> {
    fn module_count(&self) -> usize {
        self.0.module_names().len()
    }

    fn latest(
        &mut self,
        module: usize,
    ) -> std::result::Result<Option<fingereye_control::PlateReading>, DeviceError> {
        // The controller reads every tick: a stop signal or a panicked thread ends its run here, as a
        // device fault would, and the follower guard leaves the rig safe.
        if let Some(cause) = fingereye_hw::safety::stop_cause() {
            return Err(fingereye_control::DeviceError::safety_stop(format!(
                "stop requested: {cause}"
            )));
        }
        Ok(self.0.plate_reading(module))
    }
}
