//! The LEAP Hand: 16 Dynamixel X-series servos (ids 0–15: index 0–3, middle 4–7, ring 8–11,
//! thumb 12–15) on Protocol 2.0 at 4 Mbaud.
//!
//! Joint angle q (rad, the URDF's zero) and motor angle differ by a constant offset (π by
//! default: motor 180° is joint zero); 4096 ticks per turn. Setup writes, with torque off, the
//! operating mode (11 = 5, current-based position), the position P/I/D gains (84/82/80) and the
//! goal current (102, mA, used as the current limit in that mode, as the authors' driver does),
//! then turns torque on (64). Reads are one sync read of present current, velocity and position
//! (126..136); commands one sync write of goal position (116). Commanded positions are clamped to
//! the joint limits (NaN/inf are refused). Communication errors are retried within a budget, then
//! the hand holds (sends nothing more) or goes limp (broadcast torque off) as configured. A status
//! packet with the hardware-alert bit makes the driver read the servo's Hardware Error Status (70)
//! and report it.
//!
//! The driver talks to a [`ServoLink`]: on the real rig the `dynamixel2` crate's client
//! ([`LeapHand::open`]); in tests our [`super::Dxl`] over [`super::fake::FakeBus`], or either client
//! on the pseudo-terminal of [`super::pty::PtyFakeBus`].

use std::f64::consts::{PI, TAU};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::packet::{describe_hardware_error, BROADCAST_ID};
use super::{DxlError, Dynamixel2Client, IntoServoLink, ServoLink};

/// Control-table addresses (X series, XL330/XC330 table) used by the driver.
pub mod reg {
    /// Operating mode, 1 byte.
    pub const OPERATING_MODE: u16 = 11;
    /// Torque enable, 1 byte.
    pub const TORQUE_ENABLE: u16 = 64;
    /// Hardware error status, 1 byte.
    pub const HARDWARE_ERROR_STATUS: u16 = 70;
    /// Position D gain, 2 bytes.
    pub const POSITION_D_GAIN: u16 = 80;
    /// Position I gain, 2 bytes.
    pub const POSITION_I_GAIN: u16 = 82;
    /// Position P gain, 2 bytes.
    pub const POSITION_P_GAIN: u16 = 84;
    /// Goal current, 2 bytes (mA).
    pub const GOAL_CURRENT: u16 = 102;
    /// Goal position, 4 bytes.
    pub const GOAL_POSITION: u16 = 116;
    /// Present current, 2 bytes (then velocity 4 and position 4).
    pub const PRESENT_CURRENT: u16 = 126;
    /// Bytes from present current through present position.
    pub const STATE_LEN: u16 = 10;
    /// Operating mode value: current-based position control.
    pub const MODE_CURRENT_BASED_POSITION: u8 = 5;
}

/// Ticks per motor turn.
pub const TICKS_PER_REV: f64 = 4096.0;
/// Present-velocity unit, rad/s per tick (0.229 rpm).
pub const VELOCITY_UNIT_RAD_S: f64 = 0.229 * TAU / 60.0;
/// Present-current unit, A per tick (1 mA on the XL330/XC330).
pub const CURRENT_UNIT_A: f64 = 0.001;

/// URDF joint limits of leap_0..leap_15 (rad), which are the motor ids 0–15.
pub const URDF_LIMITS: [(f64, f64); 16] = [
    (-1.047, 1.047),
    (-0.314, 2.23),
    (-0.506, 1.885),
    (-0.366, 2.042),
    (-1.047, 1.047),
    (-0.314, 2.23),
    (-0.506, 1.885),
    (-0.366, 2.042),
    (-1.047, 1.047),
    (-0.314, 2.23),
    (-0.506, 1.885),
    (-0.366, 2.042),
    (-0.349, 2.094),
    (-0.47, 2.443),
    (-1.20, 1.90),
    (-1.34, 1.88),
];

/// What the hand does once the retry budget of a transaction is spent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailurePolicy {
    /// Send nothing more: the servos keep their last goal.
    Hold,
    /// Broadcast torque off (best effort): the hand goes limp.
    Limp,
}

/// LEAP Hand configuration (TOML); per-joint lists are in id order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LeapConfig {
    /// Serial device: the rig's USB adapter, or the slave path of a
    /// [`super::pty::PtyFakeBus`]; unused by the in-process fake.
    pub port: String,
    /// Baud rate.
    pub baud_rate: u32,
    /// Servo ids, one per joint, in joint order.
    pub ids: Vec<u8>,
    /// Wait for one status packet, ms.
    pub timeout_ms: u64,
    /// Retries after a failed transaction (0: one attempt only).
    pub retries: u32,
    /// What to do when the retries are spent.
    pub on_comm_failure: FailurePolicy,
    /// The safe state a run leaves the hand in when it ends (error, panic, signal or a normal end):
    /// `hold` the measured pose with torque on, or go `limp`.
    pub on_stop: FailurePolicy,
    /// Position P gain per joint (raw control-table units).
    pub kp: Vec<u16>,
    /// Position I gain per joint.
    pub ki: Vec<u16>,
    /// Position D gain per joint.
    pub kd: Vec<u16>,
    /// Current limit per joint, mA (written to goal current).
    pub current_limit_ma: Vec<u16>,
    /// Lower joint limit per joint, rad.
    pub lower_rad: Vec<f64>,
    /// Upper joint limit per joint, rad.
    pub upper_rad: Vec<f64>,
    /// Motor angle minus joint angle, rad (π on the LEAP Hand).
    pub zero_offset_rad: f64,
}

impl Default for LeapConfig {
    fn default() -> Self {
        // The authors' class defaults: kP 600, kD 200, kI 0, ×0.75 on the side-to-side motors 0, 4, 8;
        // 700 mA.
        let side = |i: usize| i == 0 || i == 4 || i == 8;
        Self {
            port: "/dev/ttyUSB0".into(),
            baud_rate: 4_000_000,
            ids: (0..16).collect(),
            timeout_ms: 20,
            retries: 2,
            on_comm_failure: FailurePolicy::Hold,
            on_stop: FailurePolicy::Hold,
            kp: (0..16).map(|i| if side(i) { 450 } else { 600 }).collect(),
            ki: vec![0; 16],
            kd: (0..16).map(|i| if side(i) { 150 } else { 200 }).collect(),
            current_limit_ma: vec![700; 16],
            lower_rad: URDF_LIMITS.iter().map(|l| l.0).collect(),
            upper_rad: URDF_LIMITS.iter().map(|l| l.1).collect(),
            zero_offset_rad: PI,
        }
    }
}

/// Baud rates an X-series servo supports.
pub const BAUD_RATES: [u32; 8] = [
    9600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000,
];

/// A configuration problem, naming the field.
#[derive(Debug, PartialEq, thiserror::Error)]
#[error("LEAP Hand config: {field}: {message}")]
pub struct LeapConfigError {
    /// The field (`(toml)` when the text does not parse).
    pub field: String,
    /// What is wrong.
    pub message: String,
    /// The TOML parser's error when the text does not parse (it names the line and column).
    #[source]
    pub source: Option<Box<toml::de::Error>>,
}

impl LeapConfig {
    /// Parses and validates TOML.
    pub fn from_toml(text: &str) -> Result<Self, LeapConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| LeapConfigError {
            field: "(toml)".into(),
            message: e.message().to_owned(),
            source: Some(Box::new(e)),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), LeapConfigError> {
        let err = |field: &str, message: String| {
            Err(LeapConfigError {
                field: field.into(),
                message,
                source: None,
            })
        };
        if !BAUD_RATES.contains(&self.baud_rate) {
            return err(
                "baud_rate",
                format!("{} is not one of {BAUD_RATES:?}", self.baud_rate),
            );
        }
        let n = self.ids.len();
        if n == 0 {
            return err("ids", "no servos".into());
        }
        for (i, id) in self.ids.iter().enumerate() {
            if *id > 252 {
                return err("ids", format!("id {id} is above 252"));
            }
            if self.ids[..i].contains(id) {
                return err("ids", format!("id {id} appears twice"));
            }
        }
        if self.timeout_ms == 0 {
            return err("timeout_ms", "must be positive".into());
        }
        for (name, len) in [
            ("kp", self.kp.len()),
            ("ki", self.ki.len()),
            ("kd", self.kd.len()),
            ("current_limit_ma", self.current_limit_ma.len()),
            ("lower_rad", self.lower_rad.len()),
            ("upper_rad", self.upper_rad.len()),
        ] {
            if len != n {
                return err(
                    name,
                    format!("has {len} entries, expected {n} (one per id)"),
                );
            }
        }
        for j in 0..n {
            let (lo, hi) = (self.lower_rad[j], self.upper_rad[j]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return err(
                    "lower_rad/upper_rad",
                    format!("joint {j}: [{lo}, {hi}] is not a finite interval"),
                );
            }
            if (lo + self.zero_offset_rad) < 0.0 || (hi + self.zero_offset_rad) > TAU {
                return err(
                    "lower_rad/upper_rad",
                    format!(
                        "joint {j}: [{lo}, {hi}] leaves the motor's one turn with offset {}",
                        self.zero_offset_rad
                    ),
                );
            }
        }
        if !self.zero_offset_rad.is_finite() {
            return err("zero_offset_rad", "must be finite".into());
        }
        Ok(())
    }

    /// Joint angle → motor ticks.
    pub fn to_ticks(&self, q: f64) -> i32 {
        ((q + self.zero_offset_rad) * TICKS_PER_REV / TAU).round() as i32
    }

    /// Motor ticks → joint angle.
    pub fn from_ticks(&self, ticks: i32) -> f64 {
        f64::from(ticks) * TAU / TICKS_PER_REV - self.zero_offset_rad
    }
}

/// What the hand did after spending its retry budget.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FailureAction {
    /// It holds its last goal.
    Held,
    /// It broadcast torque off.
    WentLimp,
    /// It tried to go limp but that write failed too.
    LimpFailed,
}

/// A LEAP Hand driver error.
#[derive(Debug, thiserror::Error)]
pub enum LeapError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] LeapConfigError),
    /// The serial port did not open.
    #[error("opening the LEAP Hand port {port}: {source}")]
    Open {
        /// The device path.
        port: String,
        /// The error.
        source: std::io::Error,
    },
    /// A command had the wrong length or a non-finite value.
    #[error("bad command: {0}")]
    BadCommand(String),
    /// Communication failed on every attempt of the budget.
    #[error("{operation}: failed {attempts} times (last: {last}); hand {action:?}")]
    Comm {
        /// What was being done.
        operation: &'static str,
        /// Attempts made.
        attempts: u32,
        /// The last error.
        last: DxlError,
        /// What the hand did then.
        action: FailureAction,
    },
    /// A servo's answer was shorter than the driver asked for.
    #[error("servo {id}: answer of {got} bytes, expected {expected}")]
    ShortReply {
        /// The servo.
        id: u8,
        /// Bytes requested.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// Servos report hardware errors (their torque is off until rebooted).
    #[error("servo hardware error: {}", describe(.0))]
    Hardware(Vec<(u8, u8)>),
}

fn describe(faults: &[(u8, u8)]) -> String {
    faults
        .iter()
        .map(|(id, bits)| format!("servo {id}: {}", describe_hardware_error(*bits)))
        .collect::<Vec<_>>()
        .join("; ")
}

/// One read of the whole hand.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HandState {
    /// Joint positions, rad.
    pub positions: Vec<f64>,
    /// Joint velocities, rad/s.
    pub velocities: Vec<f64>,
    /// Motor currents, A.
    pub currents: Vec<f64>,
}

/// The LEAP Hand over a Protocol 2.0 client: `T` is a byte [`super::Bus`] (driven by our
/// [`super::Dxl`]: [`super::fake::FakeBus`], [`super::SerialBus`]) or a ready [`ServoLink`]
/// ([`Dynamixel2Client`], the real rig's, see [`LeapHand::open`]).
#[derive(Debug)]
pub struct LeapHand<T: IntoServoLink> {
    link: T::Link,
    cfg: LeapConfig,
    /// Retries used since creation (a health figure).
    retries_used: u64,
    /// Joints clamped by the last command.
    last_clamped: usize,
}

fn retryable(e: &DxlError) -> bool {
    match e {
        DxlError::Servo { code, .. } => *code == 3, // the servo saw a CRC error
        _ => true,
    }
}

impl<T: IntoServoLink> LeapHand<T> {
    /// A driver on `transport`; validates `cfg`. Sends nothing (see
    /// [`initialize`](Self::initialize)).
    pub fn new(transport: T, cfg: LeapConfig) -> Result<Self, LeapError> {
        cfg.validate()?;
        Ok(Self {
            link: transport.into_link(Duration::from_millis(cfg.timeout_ms)),
            cfg,
            retries_used: 0,
            last_clamped: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LeapConfig {
        &self.cfg
    }

    /// Retries used so far.
    pub fn retries_used(&self) -> u64 {
        self.retries_used
    }

    /// How many joints the last command clamped to their limits.
    pub fn last_clamped(&self) -> usize {
        self.last_clamped
    }

    /// The protocol client (for diagnostics).
    pub fn dxl_mut(&mut self) -> &mut T::Link {
        &mut self.link
    }

    fn with_retries<R>(
        &mut self,
        operation: &'static str,
        mut f: impl FnMut(&mut T::Link) -> Result<R, DxlError>,
    ) -> Result<R, LeapError> {
        let attempts = self.cfg.retries + 1;
        let mut last = None;
        for attempt in 0..attempts {
            match f(&mut self.link) {
                Ok(v) => return Ok(v),
                Err(e) if retryable(&e) => {
                    tracing::warn!(operation, attempt, error = %e, "LEAP Hand transaction failed");
                    if attempt + 1 < attempts {
                        self.retries_used += 1;
                    }
                    last = Some(e);
                }
                Err(e) => {
                    last = Some(e);
                    break;
                }
            }
        }
        let action = match self.cfg.on_comm_failure {
            FailurePolicy::Hold => FailureAction::Held,
            FailurePolicy::Limp => match self.link.write(BROADCAST_ID, reg::TORQUE_ENABLE, &[0]) {
                Ok(_) => FailureAction::WentLimp,
                Err(_) => FailureAction::LimpFailed,
            },
        };
        let last = last.unwrap_or(DxlError::Timeout {
            id: BROADCAST_ID,
            timeout_ms: 0,
        });
        tracing::error!(operation, error = %last, ?action, "LEAP Hand retry budget spent");
        Err(LeapError::Comm {
            operation,
            attempts,
            last,
            action,
        })
    }

    fn sync_write_all(
        &mut self,
        operation: &'static str,
        address: u16,
        blocks: Vec<(u8, Vec<u8>)>,
    ) -> Result<(), LeapError> {
        self.with_retries(operation, |d| d.sync_write(address, &blocks))
    }

    fn per_joint_u16(&self, values: &[u16]) -> Vec<(u8, Vec<u8>)> {
        self.cfg
            .ids
            .iter()
            .zip(values)
            .map(|(id, v)| (*id, v.to_le_bytes().to_vec()))
            .collect()
    }

    /// Pings every servo, then (torque off) sets the operating mode, gains and current limits and
    /// turns torque on. Errors name the first servo that did not answer.
    pub fn initialize(&mut self) -> Result<(), LeapError> {
        for id in self.cfg.ids.clone() {
            self.with_retries("ping", |d| d.ping(id))?;
        }
        self.set_torque(false)?;
        let ids = self.cfg.ids.clone();
        let mode: Vec<(u8, Vec<u8>)> = ids
            .iter()
            .map(|id| (*id, vec![reg::MODE_CURRENT_BASED_POSITION]))
            .collect();
        self.sync_write_all("set operating mode", reg::OPERATING_MODE, mode)?;
        let kp = self.per_joint_u16(&self.cfg.kp);
        self.sync_write_all("set P gains", reg::POSITION_P_GAIN, kp)?;
        let ki = self.per_joint_u16(&self.cfg.ki);
        self.sync_write_all("set I gains", reg::POSITION_I_GAIN, ki)?;
        let kd = self.per_joint_u16(&self.cfg.kd);
        self.sync_write_all("set D gains", reg::POSITION_D_GAIN, kd)?;
        let cur = self.per_joint_u16(&self.cfg.current_limit_ma);
        self.sync_write_all("set current limits", reg::GOAL_CURRENT, cur)?;
        self.set_torque(true)?;
        self.check_hardware()
    }

    /// Turns torque on or off on every servo.
    pub fn set_torque(&mut self, on: bool) -> Result<(), LeapError> {
        let blocks = self
            .cfg
            .ids
            .iter()
            .map(|id| (*id, vec![u8::from(on)]))
            .collect();
        self.sync_write_all("set torque", reg::TORQUE_ENABLE, blocks)
    }

    /// Sends joint targets (rad), clamped to the joint limits; returns how many were clamped.
    pub fn command(&mut self, positions: &[f64]) -> Result<usize, LeapError> {
        let n = self.cfg.ids.len();
        if positions.len() != n {
            return Err(LeapError::BadCommand(format!(
                "{} positions for {n} joints",
                positions.len()
            )));
        }
        let mut clamped = 0;
        let mut blocks = Vec::with_capacity(n);
        for (j, &q) in positions.iter().enumerate() {
            if !q.is_finite() {
                return Err(LeapError::BadCommand(format!(
                    "joint {j}: {q} is not finite"
                )));
            }
            let c = q.clamp(self.cfg.lower_rad[j], self.cfg.upper_rad[j]);
            if c != q {
                clamped += 1;
            }
            blocks.push((self.cfg.ids[j], self.cfg.to_ticks(c).to_le_bytes().to_vec()));
        }
        if clamped > 0 {
            tracing::debug!(clamped, "LEAP Hand command clamped to joint limits");
        }
        self.last_clamped = clamped;
        self.sync_write_all("write goal positions", reg::GOAL_POSITION, blocks)?;
        Ok(clamped)
    }

    /// Reads positions, velocities and currents of every joint in one sync read; a hardware alert
    /// on any servo is followed up and reported as [`LeapError::Hardware`].
    pub fn read_state(&mut self) -> Result<HandState, LeapError> {
        let ids = self.cfg.ids.clone();
        let replies = self.with_retries("read state", |d| {
            d.sync_read(&ids, reg::PRESENT_CURRENT, reg::STATE_LEN)
        })?;
        let mut st = HandState::default();
        let mut alerts = false;
        for r in &replies {
            let d = &r.data;
            if d.len() < usize::from(reg::STATE_LEN) {
                return Err(LeapError::ShortReply {
                    id: r.id,
                    expected: usize::from(reg::STATE_LEN),
                    got: d.len(),
                });
            }
            alerts |= r.hardware_alert;
            let cur = i16::from_le_bytes([d[0], d[1]]);
            let vel = i32::from_le_bytes([d[2], d[3], d[4], d[5]]);
            let pos = i32::from_le_bytes([d[6], d[7], d[8], d[9]]);
            st.currents.push(f64::from(cur) * CURRENT_UNIT_A);
            st.velocities.push(f64::from(vel) * VELOCITY_UNIT_RAD_S);
            st.positions.push(self.cfg.from_ticks(pos));
        }
        if alerts {
            self.check_hardware()?;
        }
        Ok(st)
    }

    /// Reads every servo's Hardware Error Status; the nonzero ones as (id, bits).
    pub fn hardware_errors(&mut self) -> Result<Vec<(u8, u8)>, LeapError> {
        let ids = self.cfg.ids.clone();
        let replies = self.with_retries("read hardware error status", |d| {
            d.sync_read(&ids, reg::HARDWARE_ERROR_STATUS, 1)
        })?;
        Ok(replies
            .iter()
            .filter_map(|r| match r.data.first() {
                Some(&bits) if bits != 0 => Some((r.id, bits)),
                _ => None,
            })
            .collect())
    }

    fn check_hardware(&mut self) -> Result<(), LeapError> {
        let faults = self.hardware_errors()?;
        if faults.is_empty() {
            Ok(())
        } else {
            tracing::error!(faults = %describe(&faults), "LEAP Hand servo hardware error");
            Err(LeapError::Hardware(faults))
        }
    }
}

impl LeapHand<Dynamixel2Client> {
    /// The real rig: opens the configured port at the configured baud rate (4 Mbaud) with the
    /// `dynamixel2` client and initializes the hand.
    pub fn open(cfg: LeapConfig) -> Result<Self, LeapError> {
        cfg.validate()?;
        let client =
            Dynamixel2Client::open(&cfg.port, cfg.baud_rate).map_err(|e| LeapError::Open {
                port: cfg.port.clone(),
                source: e,
            })?;
        let mut hand = Self::new(client, cfg)?;
        hand.initialize()?;
        Ok(hand)
    }
}

impl LeapHand<super::SerialBus> {
    /// Opens the configured port with our own client ([`super::Dxl`] over
    /// [`super::SerialBus`]) and initializes the hand (an alternative to [`LeapHand::open`]).
    pub fn open_serial(cfg: LeapConfig) -> Result<Self, LeapError> {
        cfg.validate()?;
        let bus =
            super::SerialBus::open(&cfg.port, cfg.baud_rate).map_err(|e| LeapError::Open {
                port: cfg.port.clone(),
                source: e,
            })?;
        let mut hand = Self::new(bus, cfg)?;
        hand.initialize()?;
        Ok(hand)
    }
}

/// Sorts the driver's errors by what a control loop can do about them.
impl From<LeapError> for fingereye_control::DeviceError {
    fn from(e: LeapError) -> Self {
        use fingereye_control::DeviceError as D;
        match &e {
            LeapError::Comm { last, .. } => match last {
                DxlError::Timeout { .. } => D::Timeout(Box::new(e)),
                DxlError::Io(io)
                    if matches!(
                        io.kind(),
                        std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                    ) =>
                {
                    D::Timeout(Box::new(e))
                }
                DxlError::Io(_) => D::Disconnected(Box::new(e)),
                _ => D::Protocol(Box::new(e)),
            },
            LeapError::ShortReply { .. } => D::Protocol(Box::new(e)),
            LeapError::Hardware(_) => D::SafetyStop(Box::new(e)),
            LeapError::Open { .. } => D::Disconnected(Box::new(e)),
            LeapError::Config(_) | LeapError::BadCommand(_) => D::BadRequest(Box::new(e)),
        }
    }
}

impl<T: IntoServoLink> fingereye_control::Hand for LeapHand<T> {
    fn joint_count(&self) -> usize {
        self.cfg.ids.len()
    }

    fn joint_group(&self) -> fingereye_control::JointGroup {
        fingereye_control::JointGroup::numbered("leap_hand", "leap_", 0, self.joint_count())
    }

    fn command_positions(
        &mut self,
        positions: &[f64],
    ) -> Result<(), fingereye_control::DeviceError> {
        self.command(positions).map(|_| ()).map_err(Into::into)
    }

    fn read_positions(&mut self, out: &mut [f64]) -> Result<(), fingereye_control::DeviceError> {
        let st = self.read_state()?;
        if out.len() != st.positions.len() {
            return Err(LeapError::BadCommand(format!(
                "output has {} slots for {} joints",
                out.len(),
                st.positions.len()
            ))
            .into());
        }
        out.copy_from_slice(&st.positions);
        Ok(())
    }

    fn go_safe(&mut self) -> Result<(), fingereye_control::DeviceError> {
        match self.cfg.on_stop {
            FailurePolicy::Hold => {
                let st = self.read_state()?;
                self.command(&st.positions)?;
            }
            FailurePolicy::Limp => {
                self.link
                    .write(BROADCAST_ID, reg::TORQUE_ENABLE, &[0])
                    .map_err(|e| LeapError::Comm {
                        operation: "torque off",
                        attempts: 1,
                        last: e,
                        action: FailureAction::LimpFailed,
                    })?;
            }
        }
        Ok(())
    }
}
