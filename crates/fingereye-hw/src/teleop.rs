//! Leader–follower teleoperation over the authors' ZeroMQ request/reply JSON protocol, so an existing
//! leader station keeps working with our follower and our leader serves their follower.
//!
//! The protocol (reference implementation, `teleop_server.py`): the leader binds a REP socket, the
//! follower connects a REQ socket and sends one request per control cycle:
//! `{"command": "get_leap_joint_values"}` → `{"angles": [16 × rad]}` (LEAP joints, zero = motor 180°),
//! `{"command": "get_all_joint_values"}` → `{"angles": [7 xArm rad + 16 LEAP rad]}`,
//! `{"command": "init"}` → `{"status": "ok", "message": …}`; errors come back as
//! `{"status": "error", "message": …}`.
//!
//! Both ends validate every message: its length, that it is JSON of the expected shape, and that every
//! angle is finite and inside the joint limits (with a margin). We bind to loopback unless configured
//! otherwise.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use fingereye_control::{DeviceError, Hand};
use serde::{Deserialize, Serialize};

use crate::dxl::leap::URDF_LIMITS;
use crate::xarm::config::XARM7_LIMITS;

/// Number of LEAP Hand joints in a reply.
pub const LEAP_JOINTS: usize = 16;
/// Number of xArm7 joints in a `get_all_joint_values` reply.
pub const ARM_JOINTS: usize = 7;

/// Teleoperation link settings (TOML `[teleop]`), shared by leader and follower.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeleopConfig {
    /// Leader: the endpoint to bind (loopback by default; `tcp://*:5557` serves the network as the
    /// authors' leader does). Follower: the endpoint to connect to.
    pub endpoint: String,
    /// How long one request waits for its reply (the authors use 1000 ms), ms.
    pub timeout_ms: u64,
    /// Largest message accepted in either direction, bytes.
    pub max_message_bytes: usize,
    /// How far outside the joint limits a received angle may be before it is refused, rad.
    pub limit_margin_rad: f64,
    /// LEAP joints not taken from the leader (locked at `locked_values_rad`), e.g. `[4, …, 11]` for
    /// coin standing where middle and ring are locked.
    pub locked_joints: Vec<usize>,
    /// Values of the locked joints, rad (one per entry of `locked_joints`).
    pub locked_values_rad: Vec<f64>,
}

impl Default for TeleopConfig {
    fn default() -> Self {
        Self {
            endpoint: "tcp://127.0.0.1:5557".into(),
            timeout_ms: 1000,
            max_message_bytes: 4096,
            limit_margin_rad: 0.2,
            locked_joints: Vec::new(),
            locked_values_rad: Vec::new(),
        }
    }
}

impl TeleopConfig {
    /// Checks the settings, naming the offending field.
    pub fn validate(&self) -> Result<(), TeleopError> {
        let bad = |field: &str, message: String| {
            Err(TeleopError::Config {
                field: field.into(),
                message,
            })
        };
        if !self.endpoint.starts_with("tcp://") && !self.endpoint.starts_with("ipc://") {
            return bad(
                "endpoint",
                format!("{:?} is not a tcp:// or ipc:// endpoint", self.endpoint),
            );
        }
        if self.timeout_ms == 0 {
            return bad("timeout_ms", "must be positive".into());
        }
        if self.max_message_bytes < 64 {
            return bad(
                "max_message_bytes",
                format!("{} is too small for one reply", self.max_message_bytes),
            );
        }
        if !(self.limit_margin_rad >= 0.0) || !self.limit_margin_rad.is_finite() {
            return bad("limit_margin_rad", "must be finite and ≥ 0".into());
        }
        if self.locked_joints.len() != self.locked_values_rad.len() {
            return bad(
                "locked_values_rad",
                format!(
                    "{} values for {} locked joints",
                    self.locked_values_rad.len(),
                    self.locked_joints.len()
                ),
            );
        }
        for (&j, &v) in self.locked_joints.iter().zip(&self.locked_values_rad) {
            if j >= LEAP_JOINTS {
                return bad(
                    "locked_joints",
                    format!("joint {j} is not a LEAP joint (0–15)"),
                );
            }
            let (lo, hi) = URDF_LIMITS[j];
            if !(v >= lo && v <= hi) {
                return bad(
                    "locked_values_rad",
                    format!("joint {j}: {v} rad is outside [{lo}, {hi}]"),
                );
            }
        }
        Ok(())
    }
}

/// What teleoperation can fail with.
#[derive(Debug, thiserror::Error)]
pub enum TeleopError {
    /// A configuration field is unusable.
    #[error("teleop config: {field}: {message}")]
    Config {
        /// The field.
        field: String,
        /// Why.
        message: String,
    },
    /// ZeroMQ refused an operation.
    #[error("teleop: ZeroMQ {what} {endpoint:?}: {source}")]
    Zmq {
        /// What was being done.
        what: &'static str,
        /// The endpoint.
        endpoint: String,
        /// The library's error.
        source: zmq::Error,
    },
    /// No reply within the timeout (the leader is down or busy).
    #[error("teleop: no reply from the leader at {endpoint:?} within {timeout_ms} ms")]
    Timeout {
        /// The leader's endpoint.
        endpoint: String,
        /// The timeout, ms.
        timeout_ms: u64,
    },
    /// A message failed validation.
    #[error("teleop: invalid {direction}: {reason}")]
    Invalid {
        /// `request` or `reply`.
        direction: &'static str,
        /// What was wrong.
        reason: String,
    },
    /// A message is not JSON of the protocol's shape.
    #[error("teleop: the {direction} is not JSON of the protocol: {source}")]
    NotProtocolJson {
        /// `request` or `reply`.
        direction: &'static str,
        /// serde_json's reason (it names the line and column).
        #[source]
        source: serde_json::Error,
    },
    /// The leader answered with an error status.
    #[error("teleop: the leader reported an error: {0}")]
    Leader(String),
    /// A leader device failed.
    #[error("teleop: leader {device} failed: {source}")]
    Device {
        /// Which device.
        device: &'static str,
        /// The driver's error.
        source: DeviceError,
    },
}

/// Sorts teleoperation errors by what a control loop can do about them.
impl From<TeleopError> for DeviceError {
    fn from(e: TeleopError) -> Self {
        match &e {
            TeleopError::Timeout { .. } => Self::Timeout(Box::new(e)),
            TeleopError::Invalid { .. } | TeleopError::NotProtocolJson { .. } => {
                Self::Protocol(Box::new(e))
            }
            TeleopError::Config { .. } => Self::BadRequest(Box::new(e)),
            TeleopError::Zmq { .. } | TeleopError::Leader(_) | TeleopError::Device { .. } => {
                Self::Other(Box::new(e))
            }
        }
    }
}

/// A request of the protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// `get_leap_joint_values`: the leader hand's 16 joints.
    LeapJoints,
    /// `get_all_joint_values`: the leader arm's 7 joints, then the hand's 16.
    AllJoints,
    /// `init`: (re)initialise the leader devices.
    Init,
}

impl Request {
    /// The protocol's command string.
    pub fn command(self) -> &'static str {
        match self {
            Request::LeapJoints => "get_leap_joint_values",
            Request::AllJoints => "get_all_joint_values",
            Request::Init => "init",
        }
    }

    /// The request as sent on the wire.
    pub fn encode(self) -> Vec<u8> {
        serde_json::json!({ "command": self.command() })
            .to_string()
            .into_bytes()
    }

    /// Parses and validates a request message.
    pub fn decode(bytes: &[u8], max_bytes: usize) -> Result<Self, TeleopError> {
        let invalid = |reason: String| TeleopError::Invalid {
            direction: "request",
            reason,
        };
        if bytes.len() > max_bytes {
            return Err(invalid(format!(
                "{} bytes (at most {max_bytes})",
                bytes.len()
            )));
        }
        #[derive(Deserialize)]
        struct Wire {
            command: String,
        }
        let wire: Wire =
            serde_json::from_slice(bytes).map_err(|source| TeleopError::NotProtocolJson {
                direction: "request",
                source,
            })?;
        match wire.command.as_str() {
            "get_leap_joint_values" => Ok(Request::LeapJoints),
            "get_all_joint_values" => Ok(Request::AllJoints),
            "init" => Ok(Request::Init),
            other => Err(invalid(format!("unknown command {other:?}"))),
        }
    }
}

/// Joint angles from the leader: the arm's when asked for, and the hand's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LeaderAngles {
    /// xArm joints, rad (only for [`Request::AllJoints`]).
    pub arm: Option<[f64; ARM_JOINTS]>,
    /// LEAP joints, rad (zero = motor 180°).
    pub hand: [f64; LEAP_JOINTS],
}

/// Checks every angle is finite and within the joint limits widened by `margin`.
fn check_angles(
    angles: &[f64],
    limits: &[(f64, f64)],
    margin: f64,
    what: &str,
) -> Result<(), String> {
    for (i, (&a, &(lo, hi))) in angles.iter().zip(limits).enumerate() {
        if !a.is_finite() {
            return Err(format!("{what} joint {i} is {a}"));
        }
        if a < lo - margin || a > hi + margin {
            return Err(format!(
                "{what} joint {i} = {a:.4} rad is outside its limits [{lo:.4}, {hi:.4}] ± {margin} rad"
            ));
        }
    }
    Ok(())
}

/// Parses and validates a reply to `request`.
pub fn decode_reply(
    request: Request,
    bytes: &[u8],
    cfg: &TeleopConfig,
) -> Result<Option<LeaderAngles>, TeleopError> {
    let invalid = |reason: String| TeleopError::Invalid {
        direction: "reply",
        reason,
    };
    if bytes.len() > cfg.max_message_bytes {
        return Err(invalid(format!(
            "{} bytes (at most {})",
            bytes.len(),
            cfg.max_message_bytes
        )));
    }
    #[derive(Deserialize)]
    struct Wire {
        angles: Option<Vec<f64>>,
        status: Option<String>,
        message: Option<String>,
    }
    // Python's json.dumps writes NaN/Infinity literals, which are not JSON: serde refuses them here,
    // and that refusal is the right outcome for a non-finite angle.
    let wire: Wire =
        serde_json::from_slice(bytes).map_err(|source| TeleopError::NotProtocolJson {
            direction: "reply",
            source,
        })?;
    if wire.status.as_deref() == Some("error") {
        return Err(TeleopError::Leader(
            wire.message.unwrap_or_else(|| "(no message)".into()),
        ));
    }
    match request {
        Request::Init => match wire.status.as_deref() {
            Some(_) => Ok(None),
            None => Err(invalid("an init reply without a status".into())),
        },
        Request::LeapJoints | Request::AllJoints => {
            let angles = wire
                .angles
                .ok_or_else(|| invalid("no \"angles\" in a joint-value reply".into()))?;
            let want = if request == Request::AllJoints {
                ARM_JOINTS + LEAP_JOINTS
            } else {
                LEAP_JOINTS
            };
            if angles.len() != want {
                return Err(invalid(format!(
                    "{} angles for {} (expected {want})",
                    angles.len(),
                    request.command()
                )));
            }
            let (arm_part, hand_part) = angles.split_at(want - LEAP_JOINTS);
            check_angles(hand_part, &URDF_LIMITS, cfg.limit_margin_rad, "LEAP").map_err(invalid)?;
            check_angles(arm_part, &XARM7_LIMITS, cfg.limit_margin_rad, "xArm").map_err(invalid)?;
            let mut hand = [0.0; LEAP_JOINTS];
            hand.copy_from_slice(hand_part);
            let arm = if arm_part.is_empty() {
                None
            } else {
                let mut a = [0.0; ARM_JOINTS];
                a.copy_from_slice(arm_part);
                Some(a)
            };
            Ok(Some(LeaderAngles { arm, hand }))
        }
    }
}

/// An arm whose joint positions can be read (the leader xArm in manual mode).
pub trait JointSource: Send {
    /// The measured joint positions, rad.
    fn read_joints(&mut self) -> Result<[f64; ARM_JOINTS], DeviceError>;
}

impl JointSource for crate::xarm::XArm {
    fn read_joints(&mut self) -> Result<[f64; ARM_JOINTS], DeviceError> {
        Ok(self.joint_positions()?)
    }
}

/// The leader station's devices: a passive hand (torque off) and optionally an arm in manual mode.
pub struct LeaderDevices {
    /// The passive leader hand.
    pub hand: Box<dyn Hand + Send>,
    /// The leader arm, when the follower arm is driven kinesthetically.
    pub arm: Option<Box<dyn JointSource>>,
    /// Called on an `init` request (e.g. turn the hand's torque off again).
    pub on_init: Option<Box<dyn FnMut() -> Result<(), DeviceError> + Send>>,
}

/// Counters of a serving leader.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LeaderStats {
    /// Requests answered with angles or an init status.
    pub answered: u64,
    /// Requests refused as invalid (answered with an error status).
    pub refused: u64,
    /// Requests whose device read failed (answered with an error status).
    pub device_errors: u64,
}

/// Our leader: serves the protocol from [`LeaderDevices`] on a REP socket.
pub struct LeaderServer {
    socket: zmq::Socket,
    endpoint: String,
    devices: LeaderDevices,
    cfg: TeleopConfig,
    stats: LeaderStats,
    hand_buf: Vec<f64>,
}

fn zmq_err(what: &'static str, endpoint: &str) -> impl FnOnce(zmq::Error) -> TeleopError {
    let endpoint = endpoint.to_string();
    move |source| TeleopError::Zmq {
        what,
        endpoint,
        source,
    }
}

impl LeaderServer {
    /// Binds the REP socket at `cfg.endpoint` (`tcp://127.0.0.1:*` picks a free port).
    pub fn bind(
        ctx: &zmq::Context,
        cfg: TeleopConfig,
        devices: LeaderDevices,
    ) -> Result<Self, TeleopError> {
        cfg.validate()?;
        let ep = cfg.endpoint.as_str();
        let socket = ctx.socket(zmq::REP).map_err(zmq_err("socket", ep))?;
        socket
            .set_rcvtimeo(i32::try_from(cfg.timeout_ms).unwrap_or(i32::MAX))
            .map_err(zmq_err("set_rcvtimeo", ep))?;
        socket.set_linger(0).map_err(zmq_err("set_linger", ep))?;
        // libzmq drops an over-long message (and the peer) before we see it.
        socket
            .set_maxmsgsize(i64::try_from(cfg.max_message_bytes).unwrap_or(i64::MAX))
            .map_err(zmq_err("set_maxmsgsize", ep))?;
        socket.bind(ep).map_err(zmq_err("bind", ep))?;
        let endpoint = match socket.get_last_endpoint() {
            Ok(Ok(e)) => e,
            _ => cfg.endpoint.clone(),
        };
        Ok(Self {
            socket,
            endpoint,
            devices,
            cfg,
            stats: LeaderStats::default(),
            hand_buf: vec![0.0; LEAP_JOINTS],
        })
    }

    /// The endpoint actually bound (with the port filled in).
    pub fn endpoint(&self) -> &str {
        &self.endpoint
    }

    /// Counters so far.
    pub fn stats(&self) -> LeaderStats {
        self.stats
    }

    /// Waits up to the timeout for one request and answers it; `Ok(None)` when none came.
    pub fn serve_once(&mut self) -> Result<Option<Request>, TeleopError> {
        let msg = match self.socket.recv_bytes(0) {
            Ok(m) => m,
            // EINTR: a stop signal arrived (the caller checks for it).
            Err(zmq::Error::EAGAIN | zmq::Error::EINTR) => return Ok(None),
            Err(e) => return Err(zmq_err("recv", &self.endpoint)(e)),
        };
        let (reply, request) = match Request::decode(&msg, self.cfg.max_message_bytes) {
            Ok(req) => match self.answer(req) {
                Ok(reply) => {
                    self.stats.answered += 1;
                    (reply, Some(req))
                }
                Err(e) => {
                    self.stats.device_errors += 1;
                    tracing::warn!("{e}");
                    (error_reply(&e.to_string()), Some(req))
                }
            },
            Err(e) => {
                self.stats.refused += 1;
                tracing::warn!("{e}");
                (error_reply(&e.to_string()), None)
            }
        };
        self.socket
            .send(reply.as_bytes(), 0)
            .map_err(zmq_err("send", &self.endpoint))?;
        Ok(request)
    }

    /// Serves until `stop` is set (checked at least once per timeout).
    pub fn run(&mut self, stop: &AtomicBool) -> Result<LeaderStats, TeleopError> {
        while !stop.load(Ordering::Relaxed) {
            self.serve_once()?;
        }
        Ok(self.stats)
    }

    fn read_hand(&mut self) -> Result<[f64; LEAP_JOINTS], TeleopError> {
        self.devices
            .hand
            .read_positions(&mut self.hand_buf)
            .map_err(|source| TeleopError::Device {
                device: "hand",
                source,
            })?;
        let mut hand = [0.0; LEAP_JOINTS];
        hand.copy_from_slice(&self.hand_buf);
        for (&j, &v) in self
            .cfg
            .locked_joints
            .iter()
            .zip(&self.cfg.locked_values_rad)
        {
            hand[j] = v;
        }
        Ok(hand)
    }

    fn answer(&mut self, req: Request) -> Result<String, TeleopError> {
        match req {
            Request::LeapJoints => {
                let hand = self.read_hand()?;
                Ok(serde_json::json!({ "angles": hand.to_vec() }).to_string())
            }
            Request::AllJoints => {
                let arm = match self.devices.arm.as_mut() {
                    Some(arm) => arm.read_joints().map_err(|source| TeleopError::Device {
                        device: "arm",
                        source,
                    })?,
                    None => {
                        return Err(TeleopError::Device {
                            device: "arm",
                            source: "this leader has no arm (get_all_joint_values needs one)"
                                .into(),
                        })
                    }
                };
                let hand = self.read_hand()?;
                let mut all = arm.to_vec();
                all.extend_from_slice(&hand);
                Ok(serde_json::json!({ "angles": all }).to_string())
            }
            Request::Init => {
                if let Some(f) = self.devices.on_init.as_mut() {
                    f().map_err(|source| TeleopError::Device {
                        device: "init",
                        source,
                    })?;
                }
                Ok(
                    serde_json::json!({ "status": "ok", "message": "leader initialised" })
                        .to_string(),
                )
            }
        }
    }
}

fn error_reply(message: &str) -> String {
    serde_json::json!({ "status": "error", "message": message }).to_string()
}

/// The follower's end: one synchronous request per control cycle, with a timeout.
pub struct LeaderClient {
    ctx: zmq::Context,
    socket: Option<zmq::Socket>,
    cfg: TeleopConfig,
    timeouts: u64,
}

impl LeaderClient {
    /// Connects a REQ socket to the leader at `cfg.endpoint`.
    pub fn connect(ctx: &zmq::Context, cfg: TeleopConfig) -> Result<Self, TeleopError> {
        cfg.validate()?;
        let mut client = Self {
            ctx: ctx.clone(),
            socket: None,
            cfg,
            timeouts: 0,
        };
        client.socket = Some(client.open_socket()?);
        Ok(client)
    }

    fn open_socket(&self) -> Result<zmq::Socket, TeleopError> {
        let ep = self.cfg.endpoint.as_str();
        let s = self.ctx.socket(zmq::REQ).map_err(zmq_err("socket", ep))?;
        let t = i32::try_from(self.cfg.timeout_ms).unwrap_or(i32::MAX);
        s.set_rcvtimeo(t).map_err(zmq_err("set_rcvtimeo", ep))?;
        s.set_sndtimeo(t).map_err(zmq_err("set_sndtimeo", ep))?;
        s.set_linger(0).map_err(zmq_err("set_linger", ep))?;
        s.set_maxmsgsize(i64::try_from(self.cfg.max_message_bytes).unwrap_or(i64::MAX))
            .map_err(zmq_err("set_maxmsgsize", ep))?;
        s.connect(ep).map_err(zmq_err("connect", ep))?;
        Ok(s)
    }

    /// Requests that timed out so far.
    pub fn timeouts(&self) -> u64 {
        self.timeouts
    }

    /// Sends `request` and returns its validated reply (`None` for `init`).
    pub fn request(&mut self, request: Request) -> Result<Option<LeaderAngles>, TeleopError> {
        if self.socket.is_none() {
            self.socket = Some(self.open_socket()?);
        }
        let ep = self.cfg.endpoint.clone();
        let result = match self.socket.as_ref() {
            Some(s) => s.send(request.encode(), 0).and_then(|()| s.recv_bytes(0)),
            None => return Err(TeleopError::Leader("no socket".into())),
        };
        match result {
            Ok(bytes) => decode_reply(request, &bytes, &self.cfg),
            Err(zmq::Error::EAGAIN) => {
                // A REQ socket that missed its reply can never send again: drop it and reconnect on
                // the next request (ZeroMQ's "lazy pirate" pattern).
                self.socket = None;
                self.timeouts += 1;
                Err(TeleopError::Timeout {
                    endpoint: ep,
                    timeout_ms: self.cfg.timeout_ms,
                })
            }
            Err(e) => {
                self.socket = None;
                Err(zmq_err("request", &ep)(e))
            }
        }
    }

    /// The leader hand's joints.
    pub fn leap_angles(&mut self) -> Result<[f64; LEAP_JOINTS], TeleopError> {
        self.request(Request::LeapJoints)?
            .map(|a| a.hand)
            .ok_or_else(|| TeleopError::Leader("no angles".into()))
    }

    /// The leader arm's and hand's joints.
    pub fn all_angles(&mut self) -> Result<LeaderAngles, TeleopError> {
        self.request(Request::AllJoints)?
            .ok_or_else(|| TeleopError::Leader("no angles".into()))
    }
}

/// How long a follower waits for one reply.
pub fn reply_timeout(cfg: &TeleopConfig) -> Duration {
    Duration::from_millis(cfg.timeout_ms)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_round_trip_and_unknown_commands_are_refused() {
        for r in [Request::LeapJoints, Request::AllJoints, Request::Init] {
            assert_eq!(Request::decode(&r.encode(), 4096).ok(), Some(r));
        }
        // The authors' client sends exactly these strings.
        let authors = br#"{"command": "get_leap_joint_values"}"#;
        assert_eq!(
            Request::decode(authors, 4096).ok(),
            Some(Request::LeapJoints)
        );
        assert!(Request::decode(br#"{"command": "shutdown"}"#, 4096).is_err());
        assert!(Request::decode(b"\xff\x00garbage", 4096).is_err());
        assert!(Request::decode(&vec![b' '; 5000], 4096).is_err());
    }

    #[test]
    fn replies_are_validated() {
        let cfg = TeleopConfig::default();
        let ok = serde_json::json!({ "angles": vec![0.1; 16] }).to_string();
        let a = decode_reply(Request::LeapJoints, ok.as_bytes(), &cfg)
            .ok()
            .flatten();
        assert_eq!(a.map(|a| a.hand), Some([0.1; 16]));
        // Wrong count, a NaN literal (as Python writes it), out of range, an error status.
        let short = serde_json::json!({ "angles": vec![0.1; 15] }).to_string();
        assert!(decode_reply(Request::LeapJoints, short.as_bytes(), &cfg).is_err());
        let nan = format!("{{\"angles\": [NaN{}]}}", ", 0.0".repeat(15));
        assert!(decode_reply(Request::LeapJoints, nan.as_bytes(), &cfg).is_err());
        let mut far = vec![0.0; 16];
        far[3] = 5.0;
        let far = serde_json::json!({ "angles": far }).to_string();
        let err = decode_reply(Request::LeapJoints, far.as_bytes(), &cfg);
        assert!(matches!(err, Err(TeleopError::Invalid { .. })), "{err:?}");
        let e = br#"{"status": "error", "message": "hand unplugged"}"#;
        assert!(matches!(
            decode_reply(Request::LeapJoints, e, &cfg),
            Err(TeleopError::Leader(m)) if m == "hand unplugged"
        ));
        let all = serde_json::json!({ "angles": vec![0.2; 23] }).to_string();
        let a = decode_reply(Request::AllJoints, all.as_bytes(), &cfg)
            .ok()
            .flatten();
        assert_eq!(a.and_then(|a| a.arm), Some([0.2; 7]));
    }

    #[test]
    fn config_validation_names_the_field() {
        let cfg = TeleopConfig {
            locked_joints: vec![4, 20],
            locked_values_rad: vec![0.0, 0.0],
            ..TeleopConfig::default()
        };
        let e = cfg
            .validate()
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("locked_joints"), "{e}");
        let cfg = TeleopConfig {
            endpoint: "http://x".into(),
            ..TeleopConfig::default()
        };
        assert!(cfg.validate().is_err());
    }
}
