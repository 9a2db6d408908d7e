//! Delicate grasping: close the hand along a joint-space line until each FingerEye detects contact
//! onset, then lift (the paper's appendix "Delicate Grasping Setup and Hyperparameters").
//!
//! Tick k (every `control_dt_s`, deadline-scheduled) reads the newest frame of every sensed module,
//! updates its onset detector, decides the stops by the [`StopPolicy`], and commands interpolation
//! frame k, `initial + min(k / total_frames, 1)·(target − initial)`, to the joints still moving; a
//! stopped finger keeps its last command (so a finger whose onset shows at tick k stays at frame
//! k − 1, the frame that pressed). Once every finger has stopped, the arm lifts at the lift velocity
//! for the lift duration, re-commanded every tick, then stops. Unlike the authors' loop, the closing
//! phase ends after `max_hold_frames` at the target without (full) contact, with no lift, and a
//! module that stops delivering frames stops everything with an error.

use fingereye_sense::{ObjectPreset, Onset, OnsetConfig, OnsetDetector, OnsetEvent};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::schedule::{DeadlineScheduler, LoopStats};
use crate::traits::{dev, Arm, Clock, ControlError, DeviceKind, Hand, PlateReading, PlateStream};

/// When fingers stop closing.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopPolicy {
    /// Each sensed finger stops at its own onset; unsensed joints move until every sensed finger
    /// has stopped.
    PerFinger,
    /// The first onset of any sensed finger stops the whole hand.
    Any,
    /// The hand keeps closing until every sensed finger has detected onset, then stops (what the
    /// authors' loop does).
    All,
}

/// What a stopped finger is commanded to hold.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopHold {
    /// Its joints' measured positions at the tick it stops: it stays where the contact found it.
    /// (A position servo lags its command; holding the last command lets it travel on into the
    /// object by that lag, which on the twin's grape doubled the contact force.)
    #[default]
    Measured,
    /// Its last command, as the authors' loop does.
    LastCommand,
}

impl std::fmt::Display for StopPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::PerFinger => "per-finger",
            Self::Any => "any",
            Self::All => "all",
        })
    }
}

/// One finger: the joints it owns and the module that senses it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FingerConfig {
    /// Name for reports and errors, e.g. `index`.
    pub name: String,
    /// Hand joint indices of this finger.
    pub joints: Vec<usize>,
    /// FingerEye module index on the stream; `None` for an unsensed finger.
    pub module: Option<usize>,
    /// Onset detector of the module (required when `module` is set).
    pub onset: Option<OnsetConfig>,
}

/// The LEAP Hand's four fingers as joint groups (index 0–3, middle 4–7, ring 8–11, thumb 12–15),
/// the thumb and index sensed as modules 0 and 1 and the others unsensed; onset settings come from
/// a preset ([`DelicateGraspConfig::new`]).
pub fn leap_fingers() -> Vec<FingerConfig> {
    [
        ("thumb", 12..16, Some(0)),
        ("index", 0..4, Some(1)),
        ("middle", 4..8, None),
        ("ring", 8..12, None),
    ]
    .into_iter()
    .map(|(name, joints, module)| FingerConfig {
        name: name.into(),
        joints: joints.collect(),
        module,
        onset: None,
    })
    .collect()
}

fn default_lift_velocity() -> [f64; 3] {
    [0.0, 0.0, 0.03]
}
fn default_lift_duration() -> f64 {
    2.0
}
fn default_hold() -> u32 {
    50
}
fn default_timeout() -> f64 {
    0.1
}
fn default_start_tol() -> f64 {
    0.05
}

/// The delicate-grasp settings. SI units (rad, s, m/s).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DelicateGraspConfig {
    /// Joint positions at frame 0, rad.
    pub initial: Vec<f64>,
    /// Joint positions at frame `total_frames`, rad.
    pub target: Vec<f64>,
    /// Frames of the interpolation (≥ 1).
    pub total_frames: u32,
    /// Control period, s (the paper: 0.02).
    pub control_dt_s: f64,
    /// The fingers; every joint belongs to at most one, and joints in none move like an unsensed
    /// finger.
    pub fingers: Vec<FingerConfig>,
    /// The stop rule.
    pub policy: StopPolicy,
    /// Lift velocity in the arm base frame, m/s (default +z 0.03).
    #[serde(default = "default_lift_velocity")]
    pub lift_velocity_mps: [f64; 3],
    /// Lift duration, s (default 2; rounded to whole ticks).
    #[serde(default = "default_lift_duration")]
    pub lift_duration_s: f64,
    /// Frames to hold at the target waiting for the missing onsets before giving up (default 50).
    #[serde(default = "default_hold")]
    pub max_hold_frames: u32,
    /// Longest a sensed module may go without a new frame, or without a valid one, s (default 0.1).
    #[serde(default = "default_timeout")]
    pub sensor_timeout_s: f64,
    /// Largest start difference between the measured hand and `initial`, rad (default 0.05).
    #[serde(default = "default_start_tol")]
    pub start_tolerance_rad: f64,
    /// Optional [low, high] limit per joint, rad; commands are clamped to them.
    #[serde(default)]
    pub joint_limits: Option<Vec<[f64; 2]>>,
    /// What a stopped finger holds (default: its measured position).
    #[serde(default)]
    pub hold: StopHold,
}

impl DelicateGraspConfig {
    /// A configuration with the defaults for everything not given; `total_frames`, `control_dt_s`
    /// and the fingers' onset settings come from `preset` (see [`apply_preset`](Self::apply_preset)).
    pub fn new(
        initial: Vec<f64>,
        target: Vec<f64>,
        fingers: Vec<FingerConfig>,
        policy: StopPolicy,
        preset: &ObjectPreset,
    ) -> Self {
        let mut cfg = Self {
            initial,
            target,
            total_frames: preset.total_frames,
            control_dt_s: preset.control_dt_s,
            fingers,
            policy,
            lift_velocity_mps: default_lift_velocity(),
            lift_duration_s: default_lift_duration(),
            max_hold_frames: default_hold(),
            sensor_timeout_s: default_timeout(),
            start_tolerance_rad: default_start_tol(),
            joint_limits: None,
            hold: StopHold::default(),
        };
        cfg.apply_preset(preset);
        cfg
    }

    /// Takes frames, period and every sensed finger's onset settings from an object preset.
    pub fn apply_preset(&mut self, preset: &ObjectPreset) {
        self.total_frames = preset.total_frames;
        self.control_dt_s = preset.control_dt_s;
        for f in self.fingers.iter_mut().filter(|f| f.module.is_some()) {
            f.onset = Some(preset.onset_config());
        }
    }

    /// Checks sizes, ranges and that joints and modules are not shared.
    pub fn validate(&self) -> Result<(), ControlError> {
        let err =
            |field: String, value: String, rule| Err(ControlError::config(field, value, rule));
        let n = self.initial.len();
        if n == 0 || self.target.len() != n {
            return err(
                "target".into(),
                format!("{} joints vs {n} initial", self.target.len()),
                "initial and target need the same non-zero length",
            );
        }
        for (name, v) in [("initial", &self.initial), ("target", &self.target)] {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return err(format!("{name}[{i}]"), v[i].to_string(), "must be finite");
            }
        }
        if self.total_frames == 0 {
            return err("total_frames".into(), "0".into(), "must be ≥ 1");
        }
        let pos = |x: f64| x > 0.0 && x.is_finite();
        if !pos(self.control_dt_s) {
            return err(
                "control_dt_s".into(),
                self.control_dt_s.to_string(),
                "must be finite and > 0",
            );
        }
        if !(self.sensor_timeout_s >= self.control_dt_s && self.sensor_timeout_s.is_finite()) {
            return err(
                "sensor_timeout_s".into(),
                self.sensor_timeout_s.to_string(),
                "must be finite and ≥ control_dt_s",
            );
        }
        if !(self.lift_duration_s >= 0.0 && self.lift_duration_s.is_finite()) {
            return err(
                "lift_duration_s".into(),
                self.lift_duration_s.to_string(),
                "must be finite and ≥ 0",
            );
        }
        if self.lift_velocity_mps.iter().any(|v| !v.is_finite()) {
            return err(
                "lift_velocity_mps".into(),
                format!("{:?}", self.lift_velocity_mps),
                "must be finite",
            );
        }
        if !(self.start_tolerance_rad >= 0.0) {
            return err(
                "start_tolerance_rad".into(),
                self.start_tolerance_rad.to_string(),
                "must be ≥ 0",
            );
        }
        if let Some(lim) = &self.joint_limits {
            if lim.len() != n {
                return err(
                    "joint_limits".into(),
                    format!("{} entries", lim.len()),
                    "needs one [low, high] per joint",
                );
            }
            if let Some(i) = lim.iter().position(|[lo, hi]| !(lo <= hi)) {
                return err(
                    format!("joint_limits[{i}]"),
                    format!("{:?}", lim[i]),
                    "needs low ≤ high",
                );
            }
        }
        let mut owner = vec![None::<usize>; n];
        let mut sensed = 0;
        for (fi, f) in self.fingers.iter().enumerate() {
            let field = |s: &str| format!("fingers[{fi}].{s}");
            if f.joints.is_empty() {
                return err(field("joints"), "[]".into(), "a finger needs a joint");
            }
            for &j in &f.joints {
                match owner.get(j) {
                    None => return err(field("joints"), j.to_string(), "joint index out of range"),
                    Some(Some(other)) => {
                        return err(
                            field("joints"),
                            j.to_string(),
                            if *other == fi {
                                "joint listed twice"
                            } else {
                                "joint already belongs to another finger"
                            },
                        )
                    }
                    Some(None) => owner[j] = Some(fi),
                }
            }
            if let Some(m) = f.module {
                sensed += 1;
                if self.fingers[..fi].iter().any(|g| g.module == Some(m)) {
                    return err(
                        field("module"),
                        m.to_string(),
                        "module already senses another finger",
                    );
                }
                match &f.onset {
                    None => return err(field("onset"), "none".into(), "a sensed finger needs one"),
                    Some(o) => o.validate()?,
                }
            }
        }
        if sensed == 0 {
            return err(
                "fingers".into(),
                "no module".into(),
                "at least one finger must be sensed",
            );
        }
        Ok(())
    }
}

/// How a grasp ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GraspOutcome {
    /// Every finger stopped on contact and the arm lifted.
    Lifted,
    /// No sensed finger detected onset within the hold frames; no lift.
    NoContact,
    /// Some but not all sensed fingers detected onset within the hold frames; no lift.
    PartialContact,
}

impl std::fmt::Display for GraspOutcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Lifted => "lifted",
            Self::NoContact => "no contact",
            Self::PartialContact => "partial contact",
        })
    }
}

/// One finger's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FingerReport {
    /// The finger's name.
    pub name: String,
    /// Its module, if sensed.
    pub module: Option<usize>,
    /// Interpolation frame the finger stopped at (its last commanded frame), if it stopped.
    pub stop_frame: Option<u32>,
    /// The onset its detector found, if any.
    pub onset: Option<Onset>,
    /// Press depth of the frame that completed the onset detection, m.
    pub press_depth_at_detection_m: Option<f64>,
    /// Largest valid press depth seen during the whole grasp, m.
    pub max_press_depth_m: Option<f64>,
    /// Per tick: the finger's commanded interpolation ratio (0 = initial, 1 = target).
    pub command_ratio: Vec<f64>,
    /// Per tick: the newest press depth (NaN when none or invalid; serialised as null), m.
    pub press_depth_m: Vec<f64>,
}

/// The result of [`DelicateGrasp::run`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GraspReport {
    /// How it ended.
    pub outcome: GraspOutcome,
    /// The stop rule used.
    pub policy: StopPolicy,
    /// Closing-phase ticks, including the last one, which decided to stop (or give up) and commanded
    /// nothing; the lift starts at the next tick.
    pub closing_ticks: u32,
    /// Lift ticks run (0 without a lift).
    pub lift_ticks: u32,
    /// Distance the arm was commanded to lift, m (velocity × ticks × period).
    pub lift_distance_m: f64,
    /// Per finger, in configuration order.
    pub fingers: Vec<FingerReport>,
    /// Per tick: start time since the first tick, s.
    pub time_s: Vec<f64>,
    /// Loop timing of the closing phase.
    pub closing_stats: LoopStats,
    /// Loop timing of the lift phase, when there was one.
    pub lift_stats: Option<LoopStats>,
}

/// Per sensed finger, during a run.
struct Sensed {
    finger: usize,
    module: usize,
    detector: OnsetDetector,
    last_seq: Option<u64>,
    last_new_ns: u64,
    last_valid_ns: u64,
    latest_depth: Option<f64>,
}

/// The delicate-grasp controller.
#[derive(Clone, Debug)]
pub struct DelicateGrasp {
    cfg: DelicateGraspConfig,
}

impl DelicateGrasp {
    /// A controller; `cfg` is validated.
    pub fn new(cfg: DelicateGraspConfig) -> Result<Self, ControlError> {
        cfg.validate()?;
        Ok(Self { cfg })
    }

    /// The settings.
    pub fn config(&self) -> &DelicateGraspConfig {
        &self.cfg
    }

    /// Runs the grasp. On any error after the start the hand is re-commanded its last command (it
    /// holds), the arm is stopped, and the error is returned.
    pub fn run(
        &self,
        hand: &mut dyn Hand,
        arm: &mut dyn Arm,
        stream: &mut dyn PlateStream,
        clock: &mut dyn Clock,
    ) -> Result<GraspReport, ControlError> {
        let cfg = &self.cfg;
        let n = cfg.initial.len();
        if hand.joint_count() != n {
            return Err(ControlError::Mismatch {
                device: DeviceKind::Hand,
                what: "joints",
                got: hand.joint_count(),
                need: n,
            });
        }
        let need_modules = cfg
            .fingers
            .iter()
            .filter_map(|f| f.module)
            .max()
            .map_or(0, |m| m + 1);
        if stream.module_count() < need_modules {
            return Err(ControlError::Mismatch {
                device: DeviceKind::Stream,
                what: "modules",
                got: stream.module_count(),
                need: need_modules,
            });
        }
        let mut measured = vec![0.0; n];
        dev(
            hand.read_positions(&mut measured),
            DeviceKind::Hand,
            "reading joint positions",
        )?;
        for (j, (&m, &q0)) in measured.iter().zip(&cfg.initial).enumerate() {
            if !((m - q0).abs() <= cfg.start_tolerance_rad) {
                return Err(ControlError::NotAtInitialPose {
                    joint: j,
                    measured_rad: m,
                    initial_rad: q0,
                    tolerance_rad: cfg.start_tolerance_rad,
                });
            }
        }
        let mut command = cfg.initial.clone();
        let run = Run::new(cfg, clock.now_ns())?;
        let result = run.execute(cfg, hand, arm, stream, clock, &mut command);
        if result.is_err() {
            // Hold the hand where it is and stop the arm; report the original error.
            if let Err(e) = hand.command_positions(&command) {
                tracing::error!("safe stop: re-commanding the hand failed: {e}");
            }
            if let Err(e) = arm.stop() {
                tracing::error!("safe stop: stopping the arm failed: {e}");
            }
        }
        result
    }
}

/// The state of one run.
struct Run {
    sensed: Vec<Sensed>,
    /// Per finger, the frame it stopped at.
    stopped: Vec<Option<u32>>,
    /// Per finger, the frame its joints were last commanded (for its ratio in the trace).
    frame_of: Vec<u32>,
    /// Per joint, its finger (`None` for free joints).
    owner: Vec<Option<usize>>,
    free_stopped: bool,
    /// Per finger, whether its hold has been commanded; then the same for the free joints.
    held: Vec<bool>,
    free_held: bool,
    /// The hand's measured joints, read when a finger stops.
    measured: Vec<f64>,
    report: GraspReport,
    sched: DeadlineScheduler,
    t0_ns: u64,
}

impl Run {
    fn new(cfg: &DelicateGraspConfig, now_ns: u64) -> Result<Self, ControlError> {
        let nf = cfg.fingers.len();
        let lift_ticks = lift_ticks(cfg);
        // Every tick that can happen: frames 0..=total, the hold, the lift, plus the tick that ends
        // the hold; the trace never reallocates.
        let cap = (cfg.total_frames + cfg.max_hold_frames) as usize + 2 + lift_ticks as usize;
        let mut sensed = Vec::new();
        let mut owner = vec![None; cfg.initial.len()];
        let mut fingers = Vec::with_capacity(nf);
        for (fi, f) in cfg.fingers.iter().enumerate() {
            for &j in &f.joints {
                owner[j] = Some(fi);
            }
            if let (Some(module), Some(onset)) = (f.module, f.onset) {
                sensed.push(Sensed {
                    finger: fi,
                    module,
                    detector: OnsetDetector::new(onset)?,
                    last_seq: None,
                    last_new_ns: now_ns,
                    last_valid_ns: now_ns,
                    latest_depth: None,
                });
            }
            fingers.push(FingerReport {
                name: f.name.clone(),
                module: f.module,
                stop_frame: None,
                onset: None,
                press_depth_at_detection_m: None,
                max_press_depth_m: None,
                command_ratio: Vec::with_capacity(cap),
                press_depth_m: Vec::with_capacity(cap),
            });
        }
        let sched = DeadlineScheduler::new(cfg.control_dt_s, now_ns)?;
        Ok(Self {
            sensed,
            stopped: vec![None; nf],
            frame_of: vec![0; nf],
            owner,
            free_stopped: false,
            held: vec![false; nf],
            free_held: false,
            measured: vec![0.0; cfg.initial.len()],
            report: GraspReport {
                outcome: GraspOutcome::NoContact,
                policy: cfg.policy,
                closing_ticks: 0,
                lift_ticks: 0,
                lift_distance_m: 0.0,
                fingers,
                time_s: Vec::with_capacity(cap),
                closing_stats: sched.stats(),
                lift_stats: None,
            },
            sched,
            t0_ns: now_ns,
        })
    }

    fn execute(
        mut self,
        cfg: &DelicateGraspConfig,
        hand: &mut dyn Hand,
        arm: &mut dyn Arm,
        stream: &mut dyn PlateStream,
        clock: &mut dyn Clock,
        command: &mut [f64],
    ) -> Result<GraspReport, ControlError> {
        let total = cfg.total_frames;
        let mut frame: u32 = 0;
        let outcome = loop {
            let tick = self.sched.wait(clock);
            self.read_sensors(cfg, stream, tick.start_ns)?;
            self.decide_stops(cfg, frame);
            self.hold_stopped(cfg, hand, command)?;
            if self.all_stopped() {
                // This tick's readings (the last finger's detection among them) belong in the trace.
                self.record(cfg, tick.start_ns);
                break GraspOutcome::Lifted;
            }
            if frame > total + cfg.max_hold_frames {
                break if self.sensed.iter().any(|s| s.detector.onset().is_some()) {
                    GraspOutcome::PartialContact
                } else {
                    GraspOutcome::NoContact
                };
            }
            let ratio = (f64::from(frame) / f64::from(total)).min(1.0);
            for (j, c) in command.iter_mut().enumerate() {
                let moving = match self.owner[j] {
                    Some(fi) => self.stopped[fi].is_none(),
                    None => !self.free_stopped,
                };
                if moving {
                    let q = cfg.initial[j] + ratio * (cfg.target[j] - cfg.initial[j]);
                    *c = match &cfg.joint_limits {
                        Some(lim) => q.clamp(lim[j][0], lim[j][1]),
                        None => q,
                    };
                }
            }
            for (fi, f) in self.frame_of.iter_mut().enumerate() {
                if self.stopped[fi].is_none() {
                    *f = frame;
                }
            }
            dev(
                hand.command_positions(command),
                DeviceKind::Hand,
                "commanding joint positions",
            )?;
            self.record(cfg, tick.start_ns);
            frame += 1;
        };
        self.report.closing_ticks = frame + 1;
        self.report.closing_stats = self.sched.take_stats(clock.now_ns());
        self.report.outcome = outcome;
        if outcome == GraspOutcome::Lifted {
            let v = Vector3::from(cfg.lift_velocity_mps);
            let ticks = lift_ticks(cfg);
            for _ in 0..ticks {
                let tick = self.sched.wait(clock);
                self.read_sensors(cfg, stream, tick.start_ns)?;
                dev(
                    arm.command_velocity(v),
                    DeviceKind::Arm,
                    "commanding the lift velocity",
                )?;
                self.record(cfg, tick.start_ns);
            }
            // The last lift velocity holds for one period: until the next deadline.
            if ticks > 0 {
                let end = self.sched.next_deadline_ns();
                self.report.lift_stats = Some(self.sched.take_stats(clock.now_ns()));
                clock.sleep_until(end);
            }
            dev(arm.stop(), DeviceKind::Arm, "stopping after the lift")?;
            self.report.lift_ticks = ticks;
            self.report.lift_distance_m = v.norm() * f64::from(ticks) * cfg.control_dt_s;
        }
        Ok(self.report)
    }

    fn read_sensors(
        &mut self,
        cfg: &DelicateGraspConfig,
        stream: &mut dyn PlateStream,
        now_ns: u64,
    ) -> Result<(), ControlError> {
        for s in &mut self.sensed {
            let r: Option<PlateReading> = dev(
                stream.latest(s.module),
                DeviceKind::Stream,
                "reading the newest frame",
            )?;
            if let Some(r) = r.filter(|r| s.last_seq != Some(r.seq)) {
                s.last_seq = Some(r.seq);
                s.last_new_ns = now_ns;
                let depth = r.press_depth_m.filter(|d| d.is_finite());
                s.latest_depth = depth;
                let fr = &mut self.report.fingers[s.finger];
                if let Some(d) = depth {
                    s.last_valid_ns = now_ns;
                    fr.max_press_depth_m = Some(fr.max_press_depth_m.map_or(d, |m| m.max(d)));
                }
                if let Some(OnsetEvent::Contact(o)) = s.detector.update(r.timestamp_ns, depth) {
                    if fr.onset.is_none() {
                        fr.onset = Some(o);
                        fr.press_depth_at_detection_m = depth;
                        tracing::debug!(finger = %fr.name, ?o, "contact onset");
                    }
                }
            }
            let finger = || cfg.fingers[s.finger].name.clone();
            // Compared in ns: 0.1 s as a float sum of ticks would be off by an ulp either way.
            let timeout_ns = (cfg.sensor_timeout_s * 1e9).round() as u64;
            let age_ns = now_ns.saturating_sub(s.last_new_ns);
            let age_s = age_ns as f64 * 1e-9;
            if age_ns > timeout_ns {
                return Err(ControlError::SensorStalled {
                    module: s.module,
                    finger: finger(),
                    last_frame_age_s: age_s,
                    timeout_s: cfg.sensor_timeout_s,
                });
            }
            let invalid_ns = now_ns.saturating_sub(s.last_valid_ns);
            let invalid_s = invalid_ns as f64 * 1e-9;
            if invalid_ns > timeout_ns {
                return Err(ControlError::SensorInvalid {
                    module: s.module,
                    finger: finger(),
                    invalid_for_s: invalid_s,
                    timeout_s: cfg.sensor_timeout_s,
                });
            }
        }
        Ok(())
    }

    /// Applies the stop policy at the tick that would command `frame`: a finger stopping now keeps
    /// its last commanded frame (`frame − 1`, or 0 before any command).
    fn decide_stops(&mut self, cfg: &DelicateGraspConfig, frame: u32) {
        let last = frame.saturating_sub(1);
        let onset = |s: &Sensed| s.detector.onset().is_some();
        let stop_all = match cfg.policy {
            StopPolicy::PerFinger => {
                for s in self.sensed.iter().filter(|s| onset(s)) {
                    self.stopped[s.finger].get_or_insert(last);
                }
                // Unsensed fingers and free joints stop once every sensed finger has.
                self.sensed.iter().all(|s| self.stopped[s.finger].is_some())
            }
            StopPolicy::Any => self.sensed.iter().any(onset),
            StopPolicy::All => self.sensed.iter().all(onset),
        };
        if stop_all {
            for s in &mut self.stopped {
                s.get_or_insert(last);
            }
            self.free_stopped = true;
        }
        for (fr, s) in self.report.fingers.iter_mut().zip(&self.stopped) {
            fr.stop_frame = *s;
        }
    }

    /// Commands the fingers that stopped at this tick to hold (see [`StopHold`]): with
    /// [`StopHold::Measured`] their joints get the hand's measured positions, sent at once (the
    /// tick may end the closing phase without another command).
    fn hold_stopped(
        &mut self,
        cfg: &DelicateGraspConfig,
        hand: &mut dyn Hand,
        command: &mut [f64],
    ) -> Result<(), ControlError> {
        let any_new = (0..self.stopped.len()).any(|fi| self.stopping_now(Some(fi)))
            || self.stopping_now(None);
        if !any_new {
            return Ok(());
        }
        if cfg.hold == StopHold::Measured {
            dev(
                hand.read_positions(&mut self.measured),
                DeviceKind::Hand,
                "reading the joints of a stopping finger",
            )?;
            for (j, c) in command.iter_mut().enumerate() {
                if self.stopping_now(self.owner[j]) {
                    *c = self.measured[j];
                }
            }
            dev(
                hand.command_positions(command),
                DeviceKind::Hand,
                "commanding a stopped finger to hold",
            )?;
        }
        for fi in 0..self.stopped.len() {
            self.held[fi] |= self.stopped[fi].is_some();
        }
        self.free_held |= self.free_stopped;
        Ok(())
    }

    /// Whether the finger `owner` (`None`: the free joints) has stopped but not yet been held.
    fn stopping_now(&self, owner: Option<usize>) -> bool {
        match owner {
            Some(fi) => self.stopped[fi].is_some() && !self.held[fi],
            None => self.free_stopped && !self.free_held,
        }
    }

    fn all_stopped(&self) -> bool {
        self.free_stopped && self.stopped.iter().all(Option::is_some)
    }

    fn record(&mut self, cfg: &DelicateGraspConfig, start_ns: u64) {
        self.report
            .time_s
            .push(start_ns.saturating_sub(self.t0_ns) as f64 * 1e-9);
        let total = f64::from(cfg.total_frames);
        for (fi, fr) in self.report.fingers.iter_mut().enumerate() {
            fr.command_ratio
                .push((f64::from(self.frame_of[fi]) / total).min(1.0));
            let depth = self
                .sensed
                .iter()
                .find(|s| s.finger == fi)
                .and_then(|s| s.latest_depth);
            fr.press_depth_m.push(depth.unwrap_or(f64::NAN));
        }
    }
}

fn lift_ticks(cfg: &DelicateGraspConfig) -> u32 {
    (cfg.lift_duration_s / cfg.control_dt_s).round() as u32
}
