//! The xArm7 command client with its safety layer.
//!
//! Every response's state byte is checked: an error (0x40) or warning (0x20) flag makes the client
//! read the codes ([`reg::GET_ERROR`]), send stop (SET_STATE 4) and return
//! [`XArmError::Controller`] naming them. The only requests exempt are the ones used to inspect
//! and recover (get error, get state, clear error, clear warning, stop). Report frames are checked
//! the same way ([`XArm::check_report`]). Arm moves outside the configured limits are refused with
//! [`XArmError::Limit`], never clamped (a too-fast Cartesian velocity is scaled down only when
//! `clamp_cartesian_velocity` is set).
//!
//! Units: rad, rad/s, m, m/s at this API; the wire's mm and mm/s are converted here.

use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::Duration;

use super::config::{XArmConfig, XArmConfigError};
use super::protocol::{self, reg, state_flag, FrameError};
use super::report::{Report, ReportError, ReportReader};

/// Controller modes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// 0: position control (planned moves).
    Position = 0,
    /// 1: joint servo streaming.
    Servo = 1,
    /// 2: manual (teach) mode: the arm is moved by hand and only read, as a teleoperation leader.
    Manual = 2,
    /// 4: joint velocity.
    JointVelocity = 4,
    /// 5: Cartesian velocity.
    CartesianVelocity = 5,
}

/// Controller states that can be set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArmState {
    /// 0: start (ready to move).
    Start = 0,
    /// 3: pause.
    Pause = 3,
    /// 4: stop.
    Stop = 4,
}

/// An xArm client error.
#[derive(Debug, thiserror::Error)]
pub enum XArmError {
    /// Bad configuration.
    #[error(transparent)]
    Config(#[from] XArmConfigError),
    /// A socket operation failed (a timeout included).
    #[error("xArm I/O error while {context}: {source}")]
    Io {
        /// What was being done.
        context: &'static str,
        /// The error.
        source: std::io::Error,
    },
    /// The controller closed the connection.
    #[error("xArm disconnected: {0}")]
    Disconnected(&'static str),
    /// A response frame was malformed.
    #[error("xArm sent a malformed frame: {0}")]
    Frame(#[from] FrameError),
    /// A report frame was malformed.
    #[error("xArm report: {0}")]
    Report(#[from] ReportError),
    /// The response did not match the request.
    #[error("xArm response for register {got_register} / transaction {got_tid} does not match request {register} / {tid}")]
    Mismatch {
        /// Register sent.
        register: u8,
        /// Transaction sent.
        tid: u16,
        /// Register received.
        got_register: u8,
        /// Transaction received.
        got_tid: u16,
    },
    /// The controller rejected the command as invalid (state flag 0x08).
    #[error("xArm rejected register {0} as invalid")]
    Invalid(u8),
    /// A response carried less data than the register returns.
    #[error("xArm register {register}: expected {expected} data bytes, got {got}")]
    ShortData {
        /// Register.
        register: u8,
        /// Bytes expected.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// The controller reported an error or a warning; stop was sent.
    #[error("xArm controller error code {error_code}, warning code {warn_code} (seen on {seen_on}); stop {}", if *.stop_sent { "sent" } else { "could not be sent" })]
    Controller {
        /// Error code (0 = none).
        error_code: u8,
        /// Warning code (0 = none).
        warn_code: u8,
        /// Where it was seen (a register name or "report").
        seen_on: String,
        /// Whether the stop command went out.
        stop_sent: bool,
    },
    /// A command was outside the configured limits and was not sent.
    #[error("xArm command refused: {0}")]
    Limit(String),
}

/// The xArm7 client.
#[derive(Debug)]
pub struct XArm {
    cfg: XArmConfig,
    stream: TcpStream,
    tid: u16,
    rx: Vec<u8>,
    last_servo_target: Option<[f64; 7]>,
    reports: Option<ReportReader<TcpStream>>,
    /// Whether the last response had the not-ready flag.
    not_ready: bool,
    /// Whether the stream is out of step (reconnect before the next request).
    broken: bool,
}

fn io(context: &'static str) -> impl FnOnce(std::io::Error) -> XArmError {
    move |source| XArmError::Io { context, source }
}

fn connect(host: &str, port: u16, cfg: &XArmConfig) -> Result<TcpStream, XArmError> {
    let addrs = (host, port)
        .to_socket_addrs()
        .map_err(io("resolving the controller address"))?;
    let mut last = None;
    for a in addrs {
        match TcpStream::connect_timeout(&a, Duration::from_millis(cfg.connect_timeout_ms)) {
            Ok(s) => {
                let t = Some(Duration::from_millis(cfg.io_timeout_ms));
                s.set_read_timeout(t)
                    .map_err(io("setting the read timeout"))?;
                s.set_write_timeout(t)
                    .map_err(io("setting the write timeout"))?;
                s.set_nodelay(true).map_err(io("setting TCP_NODELAY"))?;
                return Ok(s);
            }
            Err(e) => last = Some(e),
        }
    }
    Err(XArmError::Io {
        context: "connecting to the controller",
        source: last
            .unwrap_or_else(|| std::io::Error::new(std::io::ErrorKind::NotFound, "no address")),
    })
}

fn register_name(r: u8) -> String {
    match r {
        reg::MOTION_EN => "MOTION_EN".into(),
        reg::SET_STATE => "SET_STATE".into(),
        reg::GET_STATE => "GET_STATE".into(),
        reg::GET_ERROR => "GET_ERROR".into(),
        reg::CLEAN_ERR => "CLEAN_ERR".into(),
        reg::CLEAN_WAR => "CLEAN_WAR".into(),
        reg::SET_MODE => "SET_MODE".into(),
        reg::MOVE_JOINT => "MOVE_JOINT".into(),
        reg::MOVE_SERVOJ => "MOVE_SERVOJ".into(),
        reg::GET_TCP_POSE => "GET_TCP_POSE".into(),
        reg::GET_JOINT_POS => "GET_JOINT_POS".into(),
        reg::VC_SET_CARTV => "VC_SET_CARTV".into(),
        other => format!("register {other}"),
    }
}

impl XArm {
    /// Validates `cfg` and connects to the command port.
    pub fn connect(cfg: XArmConfig) -> Result<Self, XArmError> {
        cfg.validate()?;
        let stream = connect(&cfg.host, cfg.command_port, &cfg)?;
        Ok(Self {
            cfg,
            stream,
            tid: 1,
            rx: Vec::with_capacity(64),
            last_servo_target: None,
            reports: None,
            not_ready: false,
            broken: false,
        })
    }

    /// Reconnects the command port (after [`XArmError::Disconnected`] or an I/O error).
    pub fn reconnect(&mut self) -> Result<(), XArmError> {
        self.stream = connect(&self.cfg.host, self.cfg.command_port, &self.cfg)?;
        self.rx.clear();
        self.last_servo_target = None;
        self.broken = false;
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> &XArmConfig {
        &self.cfg
    }

    /// Whether the last response said the controller was not ready (flag 0x10).
    pub fn not_ready(&self) -> bool {
        self.not_ready
    }

    /// One request/response, without the error/warning check. After an I/O or framing error the
    /// byte stream may be out of step (Modbus TCP has no resynchronisation marker), so the next
    /// request first reconnects.
    fn raw(&mut self, register: u8, params: &[u8]) -> Result<protocol::Response, XArmError> {
        if self.broken {
            tracing::warn!("xArm: reconnecting after an earlier I/O or framing error");
            self.reconnect()?;
        }
        let r = self.raw_once(register, params);
        if matches!(
            r,
            Err(XArmError::Io { .. }
                | XArmError::Disconnected(_)
                | XArmError::Frame(_)
                | XArmError::Mismatch { .. })
        ) {
            self.broken = true;
        }
        r
    }

    fn raw_once(&mut self, register: u8, params: &[u8]) -> Result<protocol::Response, XArmError> {
        let tid = self.tid;
        self.tid = if self.tid == u16::MAX {
            1
        } else {
            self.tid + 1
        };
        let frame = protocol::encode_request(tid, register, params);
        self.stream
            .write_all(&frame)
            .map_err(io("sending a command"))?;
        let mut buf = [0u8; 512];
        loop {
            if let Some((resp, used)) =
                protocol::decode_response(&self.rx).inspect_err(|_| self.rx.clear())?
            {
                self.rx.drain(..used);
                if resp.transaction_id != tid && resp.transaction_id < tid {
                    // A late answer to an earlier (timed-out) request: skip it, as the SDK does.
                    continue;
                }
                if resp.transaction_id != tid || resp.register != register {
                    return Err(XArmError::Mismatch {
                        register,
                        tid,
                        got_register: resp.register,
                        got_tid: resp.transaction_id,
                    });
                }
                self.not_ready = resp.state & state_flag::NOT_READY != 0;
                if resp.state & state_flag::INVALID != 0 {
                    return Err(XArmError::Invalid(register));
                }
                return Ok(resp);
            }
            // A socket with a read timeout is not restarted after a signal even under SA_RESTART
            // (signal(7)): the read fails with EINTR, which is no fault of the link. Read again; the
            // control loop sees the signal at its next tick.
            let n = match self.stream.read(&mut buf) {
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                r => r.map_err(io("waiting for a response"))?,
            };
            if n == 0 {
                return Err(XArmError::Disconnected(
                    "command connection closed by the controller",
                ));
            }
            self.rx.extend_from_slice(&buf[..n]);
        }
    }

    /// Reads the codes, sends stop, and builds the error.
    fn fault(&mut self, seen_on: String, codes: Option<(u8, u8)>) -> XArmError {
        let (error_code, warn_code) = match codes {
            Some(c) => c,
            None => self
                .raw(reg::GET_ERROR, &[])
                .ok()
                .and_then(|r| Some((*r.data.first()?, *r.data.get(1)?)))
                .unwrap_or((0, 0)),
        };
        let stop_sent = self.raw(reg::SET_STATE, &[ArmState::Stop as u8]).is_ok();
        tracing::error!(error_code, warn_code, %seen_on, stop_sent, "xArm controller error/warning: stopping");
        XArmError::Controller {
            error_code,
            warn_code,
            seen_on,
            stop_sent,
        }
    }

    /// A checked request: an error/warning flag stops the arm; `want` data bytes are required.
    fn request(&mut self, register: u8, params: &[u8], want: usize) -> Result<Vec<u8>, XArmError> {
        let resp = self.raw(register, params)?;
        let recovery = matches!(
            register,
            reg::GET_ERROR | reg::GET_STATE | reg::CLEAN_ERR | reg::CLEAN_WAR
        ) || (register == reg::SET_STATE && params == [ArmState::Stop as u8]);
        if !recovery && resp.state & (state_flag::ERROR | state_flag::WARNING) != 0 {
            return Err(self.fault(register_name(register), None));
        }
        if resp.data.len() < want {
            return Err(XArmError::ShortData {
                register,
                expected: want,
                got: resp.data.len(),
            });
        }
        Ok(resp.data)
    }

    /// Enables or disables motion of all joints.
    pub fn motion_enable(&mut self, enable: bool) -> Result<(), XArmError> {
        self.request(reg::MOTION_EN, &[8, u8::from(enable)], 0)
            .map(|_| ())
    }

    /// Clears the controller error.
    pub fn clean_error(&mut self) -> Result<(), XArmError> {
        self.request(reg::CLEAN_ERR, &[], 0).map(|_| ())
    }

    /// Clears the controller warning.
    pub fn clean_warn(&mut self) -> Result<(), XArmError> {
        self.request(reg::CLEAN_WAR, &[], 0).map(|_| ())
    }

    /// Sets the mode (takes effect after [`set_state`](Self::set_state) with [`ArmState::Start`]).
    pub fn set_mode(&mut self, mode: Mode) -> Result<(), XArmError> {
        self.last_servo_target = None;
        self.request(reg::SET_MODE, &[mode as u8], 0).map(|_| ())
    }

    /// Sets the state.
    pub fn set_state(&mut self, state: ArmState) -> Result<(), XArmError> {
        self.request(reg::SET_STATE, &[state as u8], 0).map(|_| ())
    }

    /// Stops the arm (SET_STATE 4).
    pub fn stop_arm(&mut self) -> Result<(), XArmError> {
        self.set_state(ArmState::Stop)
    }

    /// The controller state (0 ready/moving… 4 stopped).
    pub fn get_state(&mut self) -> Result<u8, XArmError> {
        Ok(self.request(reg::GET_STATE, &[], 1)?[0])
    }

    /// The error and warning codes.
    pub fn error_warn(&mut self) -> Result<(u8, u8), XArmError> {
        let d = self.request(reg::GET_ERROR, &[], 2)?;
        Ok((d[0], d[1]))
    }

    /// Clears error and warning, enables motion, sets `mode` and starts.
    pub fn prepare(&mut self, mode: Mode) -> Result<(), XArmError> {
        self.clean_error()?;
        self.clean_warn()?;
        self.motion_enable(true)?;
        self.set_mode(mode)?;
        self.set_state(ArmState::Start)
    }

    /// Joint positions, rad.
    pub fn joint_positions(&mut self) -> Result<[f64; 7], XArmError> {
        let d = self.request(reg::GET_JOINT_POS, &[], 28)?;
        let v = protocol::get_f32s(&d, 7).ok_or(XArmError::ShortData {
            register: reg::GET_JOINT_POS,
            expected: 28,
            got: d.len(),
        })?;
        let mut out = [0.0; 7];
        for (o, x) in out.iter_mut().zip(v) {
            if !x.is_finite() {
                return Err(XArmError::Frame(FrameError::Length(d.len())));
            }
            *o = f64::from(x);
        }
        Ok(out)
    }

    /// TCP position (m) and roll/pitch/yaw (rad).
    pub fn tcp_pose(&mut self) -> Result<([f64; 3], [f64; 3]), XArmError> {
        let d = self.request(reg::GET_TCP_POSE, &[], 24)?;
        let v = protocol::get_f32s(&d, 6).ok_or(XArmError::ShortData {
            register: reg::GET_TCP_POSE,
            expected: 24,
            got: d.len(),
        })?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(XArmError::Frame(FrameError::Length(d.len())));
        }
        let p = [
            f64::from(v[0]) * 1e-3,
            f64::from(v[1]) * 1e-3,
            f64::from(v[2]) * 1e-3,
        ];
        let r = [f64::from(v[3]), f64::from(v[4]), f64::from(v[5])];
        Ok((p, r))
    }

    fn check_joints(&self, target: &[f64; 7]) -> Result<(), XArmError> {
        for (j, &q) in target.iter().enumerate() {
            let (lo, hi) = (self.cfg.joint_lower_rad[j], self.cfg.joint_upper_rad[j]);
            if !q.is_finite() || q < lo || q > hi {
                return Err(XArmError::Limit(format!(
                    "joint {} target {q} rad is outside [{lo}, {hi}]",
                    j + 1
                )));
            }
        }
        Ok(())
    }

    /// A planned joint move (mode 0), `speed` rad/s, `acc` rad/s²; refused outside the limits.
    pub fn move_joints(
        &mut self,
        target: &[f64; 7],
        speed: f64,
        acc: f64,
    ) -> Result<(), XArmError> {
        self.check_joints(target)?;
        if !(speed > 0.0 && speed <= self.cfg.max_joint_speed_rad_s) {
            return Err(XArmError::Limit(format!(
                "joint speed {speed} rad/s is outside (0, {}]",
                self.cfg.max_joint_speed_rad_s
            )));
        }
        if !(acc > 0.0 && acc <= self.cfg.max_joint_acc_rad_s2) {
            return Err(XArmError::Limit(format!(
                "joint acceleration {acc} rad/s² is outside (0, {}]",
                self.cfg.max_joint_acc_rad_s2
            )));
        }
        let mut vals: Vec<f32> = target.iter().map(|&q| q as f32).collect();
        vals.extend([speed as f32, acc as f32, 0.0]);
        let mut p = Vec::with_capacity(40);
        protocol::put_f32s(&mut p, &vals);
        self.request(reg::MOVE_JOINT, &p, 0).map(|_| ())
    }

    /// A streamed joint servo target (mode 1); refused outside the joint limits or when a joint
    /// would move more than `max_servo_step_rad` from the previous target (or, for the first
    /// target, from the measured position).
    pub fn servo_joints(&mut self, target: &[f64; 7]) -> Result<(), XArmError> {
        self.check_joints(target)?;
        let from = match self.last_servo_target {
            Some(t) => t,
            None => self.joint_positions()?,
        };
        for j in 0..7 {
            let step = (target[j] - from[j]).abs();
            if step > self.cfg.max_servo_step_rad {
                return Err(XArmError::Limit(format!(
                    "joint {} servo step {step:.4} rad exceeds {} rad",
                    j + 1,
                    self.cfg.max_servo_step_rad
                )));
            }
        }
        let mut vals: Vec<f32> = target.iter().map(|&q| q as f32).collect();
        vals.extend([0.0, 0.0, 0.0]);
        let mut p = Vec::with_capacity(40);
        protocol::put_f32s(&mut p, &vals);
        self.request(reg::MOVE_SERVOJ, &p, 0)?;
        self.last_servo_target = Some(*target);
        Ok(())
    }

    /// A Cartesian TCP velocity (mode 5) in the base frame, m/s and rad/s, held for
    /// `velocity_duration_s`. Refused (or scaled, when configured) above the speed limits, and
    /// refused when the TCP would end outside the workspace box after the duration, unless the
    /// motion brings it closer to the box.
    pub fn cartesian_velocity(
        &mut self,
        linear: [f64; 3],
        angular: [f64; 3],
    ) -> Result<(), XArmError> {
        if linear.iter().chain(&angular).any(|v| !v.is_finite()) {
            return Err(XArmError::Limit(format!(
                "velocity {linear:?} / {angular:?} is not finite"
            )));
        }
        let norm = |v: &[f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let mut linear = linear;
        let mut angular = angular;
        for (v, max, what) in [
            (
                &mut linear,
                self.cfg.max_cartesian_speed_m_s,
                "linear speed",
            ),
            (
                &mut angular,
                self.cfg.max_angular_speed_rad_s,
                "angular speed",
            ),
        ] {
            let n = norm(v);
            if n > max {
                if self.cfg.clamp_cartesian_velocity {
                    let s = max / n;
                    v.iter_mut().for_each(|x| *x *= s);
                } else {
                    return Err(XArmError::Limit(format!("{what} {n:.4} exceeds {max}")));
                }
            }
        }
        let moving = norm(&linear) > 0.0;
        if moving {
            let (p, _) = self.tcp_pose()?;
            let d = self.cfg.velocity_duration_s;
            let end = [
                p[0] + linear[0] * d,
                p[1] + linear[1] * d,
                p[2] + linear[2] * d,
            ];
            if !self.cfg.in_workspace(&end)
                && self.cfg.workspace_distance(&end) >= self.cfg.workspace_distance(&p)
            {
                return Err(XArmError::Limit(format!(
                    "TCP would reach {end:.3?} m, outside the workspace box {:?}–{:?} m",
                    self.cfg.workspace_min_m, self.cfg.workspace_max_m
                )));
            }
        }
        let vals = [
            (linear[0] * 1e3) as f32,
            (linear[1] * 1e3) as f32,
            (linear[2] * 1e3) as f32,
            angular[0] as f32,
            angular[1] as f32,
            angular[2] as f32,
        ];
        let mut p = Vec::with_capacity(29);
        protocol::put_f32s(&mut p, &vals);
        p.push(0); // base coordinates
        p.extend_from_slice(&(self.cfg.velocity_duration_s as f32).to_le_bytes());
        self.request(reg::VC_SET_CARTV, &p, 0).map(|_| ())
    }

    /// Checks a report frame: a nonzero error or warning code stops the arm and is returned.
    pub fn check_report(&mut self, r: &Report) -> Result<(), XArmError> {
        let (e, w) = (r.error_code.unwrap_or(0), r.warn_code.unwrap_or(0));
        if e != 0 || w != 0 {
            return Err(self.fault("report".into(), Some((e, w))));
        }
        Ok(())
    }

    /// Connects the report stream (`report_port`).
    pub fn connect_reports(&mut self) -> Result<(), XArmError> {
        let s = connect(&self.cfg.host, self.cfg.report_port, &self.cfg)?;
        self.reports = Some(ReportReader::new(s));
        Ok(())
    }

    /// Blocks for the next report frame and checks it ([`check_report`](Self::check_report)).
    pub fn next_report(&mut self) -> Result<Report, XArmError> {
        let reader = self
            .reports
            .as_mut()
            .ok_or(XArmError::Disconnected("report stream not connected"))?;
        let r = reader.next_report()?;
        self.check_report(&r)?;
        Ok(r)
    }
}

/// Sorts the client's errors by what a control loop can do about them.
impl From<XArmError> for fingereye_control::DeviceError {
    fn from(e: XArmError) -> Self {
        use fingereye_control::DeviceError as D;
        match &e {
            XArmError::Io { source, .. }
                if matches!(
                    source.kind(),
                    std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock
                ) =>
            {
                D::Timeout(Box::new(e))
            }
            XArmError::Io { source, .. }
                if matches!(
                    source.kind(),
                    std::io::ErrorKind::ConnectionReset
                        | std::io::ErrorKind::ConnectionAborted
                        | std::io::ErrorKind::BrokenPipe
                        | std::io::ErrorKind::NotConnected
                        | std::io::ErrorKind::UnexpectedEof
                ) =>
            {
                D::Disconnected(Box::new(e))
            }
            XArmError::Disconnected(_) => D::Disconnected(Box::new(e)),
            XArmError::Frame(_)
            | XArmError::Report(_)
            | XArmError::Mismatch { .. }
            | XArmError::ShortData { .. } => D::Protocol(Box::new(e)),
            XArmError::Controller { .. } | XArmError::Limit(_) => D::SafetyStop(Box::new(e)),
            XArmError::Config(_) | XArmError::Invalid(_) => D::BadRequest(Box::new(e)),
            XArmError::Io { .. } => D::Other(Box::new(e)),
        }
    }
}

impl fingereye_control::Arm for XArm {
    fn command_velocity(
        &mut self,
        velocity_mps: nalgebra::Vector3<f64>,
    ) -> Result<(), fingereye_control::DeviceError> {
        self.cartesian_velocity([velocity_mps.x, velocity_mps.y, velocity_mps.z], [0.0; 3])
            .map_err(Into::into)
    }

    /// A zero Cartesian velocity: motion stops and the arm stays ready for the next command
    /// (use [`XArm::stop_arm`] for a controller stop).
    fn stop(&mut self) -> Result<(), fingereye_control::DeviceError> {
        self.cartesian_velocity([0.0; 3], [0.0; 3])
            .map_err(Into::into)
    }

    /// A zero velocity, then the controller's stop (SET_STATE 4), tried even when the first fails.
    fn go_safe(&mut self) -> Result<(), fingereye_control::DeviceError> {
        let zero = self.cartesian_velocity([0.0; 3], [0.0; 3]);
        self.stop_arm()?;
        zero.map_err(Into::into)
    }
}
