//! A deterministic simulated world for the control loops: a hand, an arm, scripted objects pressed by
//! FingerEye plates, and the FingerEye stream.
//!
//! - **Hand**: joints follow their commands exactly (no lag): the commanded pose is the pose. Each
//!   finger's tip travels along its closing direction by `lever_arm_m` × the joint-space distance
//!   moved toward the finger's target (the projection of q − q_initial on the unit initial → target
//!   direction of its joints).
//! - **Contact**: an object touches a finger's plate when the tip travel exceeds `contact_at_m`. The
//!   penetration is shared by springs in series: the object (`stiffness_n_per_m`), the plate
//!   (`plate_stiffness_n_per_m`, default 736 N/m, the normal stiffness implied by the paper's
//!   F_min / ΔL_min) and optionally the position-controlled finger (`hand_stiffness_n_per_m`; rigid
//!   when absent). Plate deflection δ = penetration·k_s/(k_s + k_plate) with k_s the series stiffness
//!   of object and finger, force = k_plate·δ. The object counts as broken once the force has exceeded
//!   its `break_force_n` (it keeps resisting: the record is what matters).
//! - **Stream**: every module captures a frame each `frame_period_s` on the shared clock (sampled when
//!   read, from the pose of that moment: commands only change at ticks, so lazily sampled frames see
//!   the right pose). Each reading is the true δ plus seeded Gaussian noise, delivered
//!   `latency_frames` frames late; faults: stop capturing after a frame, or one processing delay.
//! - **Arm**: integrates the commanded velocity on the shared clock.
//!
//! The handles ([`SimHand`], [`SimArm`], [`SimStream`]) share one state; the [`SimWorld`] reads it.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::traits::{Arm, Clock, ControlError, DeviceError, Hand, PlateReading, PlateStream};

/// The plate's normal stiffness implied by the paper (F_min,z / ΔL_min,z = 9.93 mN / 13.5 µm), N/m.
pub const PAPER_PLATE_STIFFNESS_N_PER_M: f64 = 736.0;

/// A scripted object in front of one finger.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimObject {
    /// Tip travel at first touch, m.
    pub contact_at_m: f64,
    /// Object stiffness, N/m.
    pub stiffness_n_per_m: f64,
    /// Force above which it breaks, N.
    pub break_force_n: f64,
}

/// One simulated finger.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimFinger {
    /// Its hand joints.
    pub joints: Vec<usize>,
    /// Its FingerEye module, if any.
    pub module: Option<usize>,
    /// Tip travel per radian of joint-space motion toward the target, m/rad.
    pub lever_arm_m: f64,
    /// The object it will touch, if any.
    pub object: Option<SimObject>,
}

/// A one-off processing delay injected into the stream.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DelayOnce {
    /// The first read at or after this time (since the clock origin) is delayed, s.
    pub at_s: f64,
    /// By this much, s.
    pub delay_s: f64,
}

/// The simulated world's settings. SI units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    /// Hand joint positions at the start, rad.
    pub initial: Vec<f64>,
    /// The pose the fingers close toward (defines each finger's closing direction), rad.
    pub target: Vec<f64>,
    /// The fingers.
    pub fingers: Vec<SimFinger>,
    /// Plate normal stiffness, N/m.
    pub plate_stiffness_n_per_m: f64,
    /// Stiffness of a position-controlled finger at the tip, N/m; `None` for a rigid finger.
    pub hand_stiffness_n_per_m: Option<f64>,
    /// σ of the Gaussian noise on press depth, m.
    pub noise_sigma_m: f64,
    /// Whole frames between capture and delivery.
    pub latency_frames: u32,
    /// Camera frame period, s.
    pub frame_period_s: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Fault: no frames are captured after this frame index.
    pub stop_after_frame: Option<u64>,
    /// Fault: one processing delay.
    pub delay_once: Option<DelayOnce>,
}

impl SimConfig {
    /// Defaults (plate 736 N/m, rigid fingers, σ 0.3 µm, no latency, 0.02 s frames, no faults).
    pub fn new(initial: Vec<f64>, target: Vec<f64>, fingers: Vec<SimFinger>) -> Self {
        Self {
            initial,
            target,
            fingers,
            plate_stiffness_n_per_m: PAPER_PLATE_STIFFNESS_N_PER_M,
            hand_stiffness_n_per_m: None,
            noise_sigma_m: 0.3e-6,
            latency_frames: 0,
            frame_period_s: 0.02,
            seed: 0,
            stop_after_frame: None,
            delay_once: None,
        }
    }

    fn validate(&self) -> Result<(), ControlError> {
        let bad = |f: String, v: String, r| Err(ControlError::config(f, v, r));
        let n = self.initial.len();
        if self.target.len() != n {
            return bad(
                "sim.target".into(),
                self.target.len().to_string(),
                "needs initial's length",
            );
        }
        let pos = |x: f64| x > 0.0 && x.is_finite();
        for (name, v) in [
            ("plate_stiffness_n_per_m", self.plate_stiffness_n_per_m),
            ("frame_period_s", self.frame_period_s),
            (
                "hand_stiffness_n_per_m",
                self.hand_stiffness_n_per_m.unwrap_or(1.0),
            ),
        ] {
            if !pos(v) {
                return bad(
                    format!("sim.{name}"),
                    v.to_string(),
                    "must be finite and > 0",
                );
            }
        }
        if !(self.noise_sigma_m >= 0.0 && self.noise_sigma_m.is_finite()) {
            return bad(
                "sim.noise_sigma_m".into(),
                self.noise_sigma_m.to_string(),
                "must be ≥ 0",
            );
        }
        for (i, f) in self.fingers.iter().enumerate() {
            if let Some(&j) = f.joints.iter().find(|&&j| j >= n) {
                return bad(
                    format!("sim.fingers[{i}].joints"),
                    j.to_string(),
                    "out of range",
                );
            }
            if !f.lever_arm_m.is_finite() {
                return bad(
                    format!("sim.fingers[{i}].lever_arm_m"),
                    f.lever_arm_m.to_string(),
                    "must be finite",
                );
            }
            if let Some(o) = &f.object {
                if !(pos(o.stiffness_n_per_m) && pos(o.break_force_n) && o.contact_at_m.is_finite())
                {
                    return bad(
                        format!("sim.fingers[{i}].object"),
                        format!("{o:?}"),
                        "stiffness and break force must be > 0, contact finite",
                    );
                }
            }
        }
        Ok(())
    }

    /// Tip travel of finger `fi` at joint positions `q`, m.
    pub fn tip_travel_m(&self, fi: usize, q: &[f64]) -> f64 {
        let f = &self.fingers[fi];
        let (mut dot, mut len2) = (0.0, 0.0);
        for &j in &f.joints {
            let d = self.target[j] - self.initial[j];
            dot += (q[j] - self.initial[j]) * d;
            len2 += d * d;
        }
        if len2 > 0.0 {
            f.lever_arm_m * dot / len2.sqrt()
        } else {
            0.0
        }
    }

    /// (true plate deflection = press depth m, contact force N) of finger `fi` at `q`.
    pub fn contact(&self, fi: usize, q: &[f64]) -> (f64, f64) {
        let Some(o) = self.fingers[fi].object else {
            return (0.0, 0.0);
        };
        let pen = self.tip_travel_m(fi, q) - o.contact_at_m;
        if pen <= 0.0 {
            return (0.0, 0.0);
        }
        let k_s = match self.hand_stiffness_n_per_m {
            Some(k_h) => 1.0 / (1.0 / o.stiffness_n_per_m + 1.0 / k_h),
            None => o.stiffness_n_per_m,
        };
        let k_p = self.plate_stiffness_n_per_m;
        let delta = pen * k_s / (k_s + k_p);
        (delta, k_p * delta)
    }

    /// The first frame of an `total_frames` interpolation initial → target at which finger `fi`'s true
    /// press depth exceeds `threshold_m`, if any.
    pub fn crossing_frame(&self, fi: usize, threshold_m: f64, total_frames: u32) -> Option<u32> {
        let mut q = self.initial.clone();
        (0..=total_frames).find(|&k| {
            let r = f64::from(k) / f64::from(total_frames);
            for (j, qj) in q.iter_mut().enumerate() {
                *qj = self.initial[j] + r * (self.target[j] - self.initial[j]);
            }
            self.contact(fi, &q).0 > threshold_m
        })
    }
}

/// What the world records of one finger.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct SimFingerState {
    /// Current true press depth (plate deflection), m.
    pub press_depth_m: f64,
    /// Current contact force, N.
    pub force_n: f64,
    /// Largest contact force so far, N.
    pub max_force_n: f64,
    /// Whether the force ever exceeded the object's break force.
    pub broken: bool,
}

struct State {
    cfg: SimConfig,
    clock: Box<dyn Clock>,
    q: Vec<f64>,
    commands: u64,
    fingers: Vec<SimFingerState>,
    arm_pos: Vector3<f64>,
    arm_vel: Vector3<f64>,
    arm_t_ns: u64,
    arm_velocity_commands: u64,
    arm_stops: u64,
    rng: ChaCha8Rng,
    noise: Normal<f64>,
    next_capture: u64,
    captures: Vec<VecDeque<PlateReading>>,
    delay_done: bool,
}

impl State {
    fn update_contacts(&mut self) {
        for fi in 0..self.fingers.len() {
            let (d, f) = self.cfg.contact(fi, &self.q);
            let s = &mut self.fingers[fi];
            s.press_depth_m = d;
            s.force_n = f;
            s.max_force_n = s.max_force_n.max(f);
            if let Some(o) = self.cfg.fingers[fi].object {
                s.broken |= f > o.break_force_n;
            }
        }
    }

    fn capture_frames(&mut self) {
        let now = self.clock.now_ns();
        let period_ns = (self.cfg.frame_period_s * 1e9).round() as u64;
        let keep = self.cfg.latency_frames as usize + 1;
        while self.next_capture * period_ns <= now
            && self
                .cfg
                .stop_after_frame
                .is_none_or(|n| self.next_capture <= n)
        {
            for (m, ring) in self.captures.iter_mut().enumerate() {
                let truth = self
                    .cfg
                    .fingers
                    .iter()
                    .position(|f| f.module == Some(m))
                    .map_or(0.0, |fi| self.fingers[fi].press_depth_m);
                if ring.len() == keep {
                    ring.pop_front();
                }
                ring.push_back(PlateReading {
                    seq: self.next_capture,
                    timestamp_ns: self.next_capture * period_ns,
                    press_depth_m: Some(truth + self.noise.sample(&mut self.rng)),
                });
            }
            self.next_capture += 1;
        }
        if let Some(d) = self.cfg.delay_once.filter(|_| !self.delay_done) {
            if now as f64 >= d.at_s * 1e9 {
                self.delay_done = true;
                self.clock
                    .sleep_until(now + (d.delay_s * 1e9).round() as u64);
            }
        }
    }

    fn integrate_arm(&mut self) {
        let now = self.clock.now_ns();
        self.arm_pos += self.arm_vel * (now.saturating_sub(self.arm_t_ns) as f64 * 1e-9);
        self.arm_t_ns = now;
    }
}

/// The simulated world; hand out its devices with [`hand`](Self::hand), [`arm`](Self::arm) and
/// [`stream`](Self::stream).
#[derive(Clone)]
pub struct SimWorld {
    state: Rc<RefCell<State>>,
}

impl SimWorld {
    /// A world at `cfg.initial` whose devices tell time by `clock` (share it with the controller).
    pub fn new(cfg: SimConfig, clock: Box<dyn Clock>) -> Result<Self, ControlError> {
        cfg.validate()?;
        let noise = Normal::new(0.0, cfg.noise_sigma_m).map_err(|_| {
            ControlError::config("sim.noise_sigma_m", cfg.noise_sigma_m, "must be ≥ 0")
        })?;
        let modules = cfg
            .fingers
            .iter()
            .filter_map(|f| f.module)
            .max()
            .map_or(0, |m| m + 1);
        let mut state = State {
            q: cfg.initial.clone(),
            commands: 0,
            fingers: vec![SimFingerState::default(); cfg.fingers.len()],
            arm_pos: Vector3::zeros(),
            arm_vel: Vector3::zeros(),
            arm_t_ns: clock.now_ns(),
            arm_velocity_commands: 0,
            arm_stops: 0,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            noise,
            next_capture: 0,
            captures: (0..modules)
                .map(|_| VecDeque::with_capacity(cfg.latency_frames as usize + 1))
                .collect(),
            delay_done: false,
            clock,
            cfg,
        };
        state.update_contacts();
        Ok(Self {
            state: Rc::new(RefCell::new(state)),
        })
    }

    /// The hand device.
    pub fn hand(&self) -> SimHand {
        SimHand(self.state.clone())
    }

    /// The arm device.
    pub fn arm(&self) -> SimArm {
        SimArm(self.state.clone())
    }

    /// The FingerEye stream device.
    pub fn stream(&self) -> SimStream {
        SimStream(self.state.clone())
    }

    /// The world's settings.
    pub fn config(&self) -> SimConfig {
        self.state.borrow().cfg.clone()
    }

    /// The joint positions (= the last command).
    pub fn joints(&self) -> Vec<f64> {
        self.state.borrow().q.clone()
    }

    /// Hand commands received.
    pub fn hand_commands(&self) -> u64 {
        self.state.borrow().commands
    }

    /// Finger `fi`'s contact record.
    pub fn finger(&self, fi: usize) -> SimFingerState {
        self.state.borrow().fingers[fi]
    }

    /// Whether any object broke.
    pub fn any_broken(&self) -> bool {
        self.state.borrow().fingers.iter().any(|f| f.broken)
    }

    /// The largest contact force on any finger so far, N.
    pub fn max_force_n(&self) -> f64 {
        let s = self.state.borrow();
        s.fingers.iter().map(|f| f.max_force_n).fold(0.0, f64::max)
    }

    /// Arm displacement from the start (integrated up to now), m.
    pub fn arm_position_m(&self) -> Vector3<f64> {
        let mut s = self.state.borrow_mut();
        s.integrate_arm();
        s.arm_pos
    }

    /// The arm's current commanded velocity, m/s.
    pub fn arm_velocity_mps(&self) -> Vector3<f64> {
        self.state.borrow().arm_vel
    }

    /// (velocity commands, stops) the arm received.
    pub fn arm_calls(&self) -> (u64, u64) {
        let s = self.state.borrow();
        (s.arm_velocity_commands, s.arm_stops)
    }
}

/// The simulated hand.
pub struct SimHand(Rc<RefCell<State>>);

impl Hand for SimHand {
    fn joint_count(&self) -> usize {
        self.0.borrow().q.len()
    }

    fn command_positions(&mut self, positions: &[f64]) -> Result<(), DeviceError> {
        let mut s = self.0.borrow_mut();
        if positions.len() != s.q.len() {
            return Err(DeviceError::bad_request(format!(
                "{} positions for {} joints",
                positions.len(),
                s.q.len()
            )));
        }
        s.q.copy_from_slice(positions);
        s.commands += 1;
        s.update_contacts();
        Ok(())
    }

    fn read_positions(&mut self, out: &mut [f64]) -> Result<(), DeviceError> {
        let s = self.0.borrow();
        if out.len() != s.q.len() {
            return Err(DeviceError::bad_request(format!(
                "{} slots for {} joints",
                out.len(),
                s.q.len()
            )));
        }
        out.copy_from_slice(&s.q);
        Ok(())
    }
}

/// The simulated arm.
pub struct SimArm(Rc<RefCell<State>>);

impl Arm for SimArm {
    fn command_velocity(&mut self, velocity_mps: Vector3<f64>) -> Result<(), DeviceError> {
        let mut s = self.0.borrow_mut();
        s.integrate_arm();
        s.arm_vel = velocity_mps;
        s.arm_velocity_commands += 1;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        let mut s = self.0.borrow_mut();
        s.integrate_arm();
        s.arm_vel = Vector3::zeros();
        s.arm_stops += 1;
        Ok(())
    }
}

/// The simulated FingerEye stream.
pub struct SimStream(Rc<RefCell<State>>);

impl PlateStream for SimStream {
    fn module_count(&self) -> usize {
        self.0.borrow().captures.len()
    }

    fn latest(&mut self, module: usize) -> Result<Option<PlateReading>, DeviceError> {
        let mut s = self.0.borrow_mut();
        s.capture_frames();
        let keep = s.cfg.latency_frames as usize + 1;
        match s.captures.get(module) {
            None => Err(DeviceError::bad_request(format!("no module {module}"))),
            Some(ring) if ring.len() == keep => Ok(ring.front().copied()),
            Some(_) => Ok(None),
        }
    }
}
