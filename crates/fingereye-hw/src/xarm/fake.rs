//! A fake xArm controller on loopback: a command server speaking the private framing (the
//! registers of [`super::protocol::reg`]) and a report server streaming normal/rich/real frames,
//! over shared joint/TCP state. Faults: inject error and warning codes (flagged in every response
//! and report, as the controller does), drop the connection after N more requests, answer the
//! next request with a truncated/malformed frame.
//!
//! Emulation is kinematic, not dynamic: a joint move or servo target sets the joints at once; a
//! Cartesian velocity moves the TCP by v × duration at once (there is no forward kinematics, the
//! TCP pose is its own state). Motion commands are ignored unless motion is enabled, the state is
//! 0 (start), the mode matches and no error is present. Unknown registers answer the invalid flag.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use super::protocol::{self, reg, state_flag};
use super::report::{self, Report};

/// The fake controller's state.
#[derive(Clone, Debug, Default)]
pub struct FakeArmState {
    /// Joint angles, rad.
    pub joints: [f64; 7],
    /// TCP position, m.
    pub tcp_m: [f64; 3],
    /// TCP roll/pitch/yaw, rad.
    pub rpy: [f64; 3],
    /// Mode (0, 1, 4, 5).
    pub mode: u8,
    /// State (0 start … 4 stop).
    pub state: u8,
    /// Motion enabled.
    pub enabled: bool,
    /// Error code (0 none).
    pub error_code: u8,
    /// Warning code (0 none).
    pub warn_code: u8,
    /// Every request received: (register, params).
    pub log: Vec<(u8, Vec<u8>)>,
    /// Close the command connection after this many more requests.
    pub drop_after: Option<usize>,
    /// Answer the next request with a truncated frame and close.
    pub truncate_next: bool,
    /// The last Cartesian velocity (mm/s, rad/s) and duration received.
    pub last_cart_velocity: Option<([f32; 6], f32)>,
    /// Stop commands (SET_STATE 4) received.
    pub stops: usize,
    /// The Cartesian velocity being executed: since when, m/s, and how long it has left, s. A real
    /// controller holds a velocity for its duration or until the next command replaces it, so the
    /// TCP moves by velocity × time actually elapsed, not by velocity × duration per command.
    pub motion: Option<(std::time::Instant, [f64; 3], f64)>,
}

impl FakeArmState {
    fn flags(&self) -> u8 {
        let mut s = 0;
        if self.error_code != 0 {
            s |= state_flag::ERROR;
        }
        if self.warn_code != 0 {
            s |= state_flag::WARNING;
        }
        s
    }
    fn can_move(&self, mode: u8) -> bool {
        self.enabled && self.state == 0 && self.mode == mode && self.error_code == 0
    }
    /// Applies the executing velocity up to now.
    fn settle(&mut self) {
        if let Some((since, v, left)) = self.motion {
            let now = std::time::Instant::now();
            let dt = now.duration_since(since).as_secs_f64().min(left);
            for k in 0..3 {
                self.tcp_m[k] += v[k] * dt;
            }
            self.motion = (left - dt > 0.0).then_some((now, v, left - dt));
        }
    }
    /// Handles one request; returns (state byte, data).
    fn handle(&mut self, register: u8, p: &[u8]) -> (u8, Vec<u8>) {
        self.settle();
        self.log.push((register, p.to_vec()));
        let f32s = |n: usize| protocol::get_f32s(p, n);
        let mut data = Vec::new();
        let mut invalid = false;
        match register {
            reg::MOTION_EN => match p {
                [_, en] => self.enabled = *en != 0,
                _ => invalid = true,
            },
            reg::SET_STATE => match p {
                [s] => {
                    self.state = *s;
                    if *s == 4 {
                        self.stops += 1;
                        self.last_cart_velocity = None;
                        self.motion = None;
                    }
                }
                _ => invalid = true,
            },
            reg::GET_STATE => data.push(self.state),
            reg::GET_ERROR => data.extend([self.error_code, self.warn_code]),
            reg::CLEAN_ERR => self.error_code = 0,
            reg::CLEAN_WAR => self.warn_code = 0,
            reg::SET_MODE => match p {
                [m] => self.mode = *m,
                _ => invalid = true,
            },
            reg::MOVE_JOINT | reg::MOVE_SERVOJ => match f32s(10) {
                Some(v) => {
                    let mode = if register == reg::MOVE_JOINT { 0 } else { 1 };
                    if self.can_move(mode) {
                        for j in 0..7 {
                            self.joints[j] = f64::from(v[j]);
                        }
                    }
                }
                None => invalid = true,
            },
            reg::VC_SET_CARTV => match (f32s(6), p.get(24)) {
                (Some(v), Some(_coord)) => {
                    let dur = p
                        .get(25..29)
                        .map_or(0.0, |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]));
                    if self.can_move(5) {
                        let vel = [0, 1, 2].map(|k| f64::from(v[k]) * 1e-3);
                        self.motion = Some((std::time::Instant::now(), vel, f64::from(dur)));
                        let mut a = [0f32; 6];
                        a.copy_from_slice(&v);
                        self.last_cart_velocity = Some((a, dur));
                    }
                }
                _ => invalid = true,
            },
            reg::GET_TCP_POSE => {
                let v: Vec<f32> = self
                    .tcp_m
                    .iter()
                    .map(|x| (x * 1e3) as f32)
                    .chain(self.rpy.iter().map(|x| *x as f32))
                    .collect();
                protocol::put_f32s(&mut data, &v);
            }
            reg::GET_JOINT_POS => {
                let v: Vec<f32> = self.joints.iter().map(|x| *x as f32).collect();
                protocol::put_f32s(&mut data, &v);
            }
            _ => invalid = true,
        }
        let mut state = self.flags();
        if invalid {
            state |= state_flag::INVALID;
        }
        (state, data)
    }

    /// The state as a report frame.
    pub fn report(&self) -> Report {
        Report {
            size: 0,
            state: self.state,
            mode: self.mode,
            cmd_num: 0,
            joints_rad: self.joints,
            tcp_position_m: self.tcp_m,
            tcp_rpy_rad: self.rpy,
            torques_nm: [0.0; 7],
            error_code: Some(self.error_code),
            warn_code: Some(self.warn_code),
        }
    }
}

/// A running fake controller; dropping it shuts it down.
#[derive(Debug)]
pub struct FakeXArm {
    /// The command port's address.
    pub command_addr: SocketAddr,
    /// The report port's address.
    pub report_addr: SocketAddr,
    state: Arc<Mutex<FakeArmState>>,
    shutdown: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

fn lock(m: &Mutex<FakeArmState>) -> MutexGuard<'_, FakeArmState> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn serve_commands(mut s: TcpStream, state: Arc<Mutex<FakeArmState>>, shutdown: Arc<AtomicBool>) {
    let _ = s.set_read_timeout(Some(Duration::from_millis(20)));
    let mut buf = Vec::new();
    let mut chunk = [0u8; 512];
    while !shutdown.load(Ordering::Relaxed) {
        match s.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(_) => return,
        }
        loop {
            match protocol::decode_request(&buf) {
                Ok(Some((req, used))) => {
                    buf.drain(..used);
                    let mut st = lock(&state);
                    if let Some(n) = st.drop_after {
                        if n == 0 {
                            st.drop_after = None;
                            return; // closes the socket without answering
                        }
                        st.drop_after = Some(n - 1);
                    }
                    let (flags, data) = st.handle(req.register, &req.params);
                    let mut out =
                        protocol::encode_response(req.transaction_id, req.register, flags, &data);
                    let truncate = std::mem::take(&mut st.truncate_next);
                    drop(st);
                    if truncate {
                        // Claim more data than is sent, then close: a short frame.
                        out[5] = out[5].wrapping_add(8);
                        let _ = s.write_all(&out);
                        return;
                    }
                    if s.write_all(&out).is_err() {
                        return;
                    }
                }
                Ok(None) => break,
                Err(_) => return, // a real controller drops a client speaking garbage
            }
        }
    }
}

fn serve_reports(
    mut s: TcpStream,
    state: Arc<Mutex<FakeArmState>>,
    shutdown: Arc<AtomicBool>,
    len: usize,
    period: Duration,
) {
    while !shutdown.load(Ordering::Relaxed) {
        let frame = report::encode_report(len, &lock(&state).report());
        if s.write_all(&frame).is_err() {
            return;
        }
        std::thread::sleep(period);
    }
}

fn accept_loop<F>(l: TcpListener, shutdown: Arc<AtomicBool>, f: F)
where
    F: Fn(TcpStream) + Send + Sync + 'static,
{
    let f = Arc::new(f);
    if l.set_nonblocking(true).is_err() {
        return;
    }
    while !shutdown.load(Ordering::Relaxed) {
        match l.accept() {
            Ok((s, _)) => {
                let _ = s.set_nonblocking(false);
                let _ = s.set_nodelay(true);
                let f = Arc::clone(&f);
                std::thread::spawn(move || f(s));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    }
}

impl FakeXArm {
    /// Starts a fake on loopback ephemeral ports; reports of `report_len` bytes (87 or 135 real, 145 normal, 587 rich)
    /// every `report_period`.
    pub fn start(report_len: usize, report_period: Duration) -> std::io::Result<Self> {
        let cmd = TcpListener::bind("127.0.0.1:0")?;
        let rep = TcpListener::bind("127.0.0.1:0")?;
        let command_addr = cmd.local_addr()?;
        let report_addr = rep.local_addr()?;
        let state = Arc::new(Mutex::new(FakeArmState {
            joints: [0.0, 0.05, 0.0, 0.44, 0.0, 0.35, 0.0],
            tcp_m: [0.4, 0.0, 0.3],
            rpy: [std::f64::consts::PI, 0.0, 0.0],
            state: 4,
            ..FakeArmState::default()
        }));
        let shutdown = Arc::new(AtomicBool::new(false));
        let (s1, d1) = (Arc::clone(&state), Arc::clone(&shutdown));
        let t1 = std::thread::spawn(move || {
            let d = Arc::clone(&d1);
            accept_loop(cmd, d1, move |s| {
                serve_commands(s, Arc::clone(&s1), Arc::clone(&d))
            });
        });
        let (s2, d2) = (Arc::clone(&state), Arc::clone(&shutdown));
        let t2 = std::thread::spawn(move || {
            let d = Arc::clone(&d2);
            accept_loop(rep, d2, move |s| {
                serve_reports(
                    s,
                    Arc::clone(&s2),
                    Arc::clone(&d),
                    report_len,
                    report_period,
                )
            });
        });
        Ok(Self {
            command_addr,
            report_addr,
            state,
            shutdown,
            threads: vec![t1, t2],
        })
    }

    /// Locks the shared state.
    pub fn state(&self) -> MutexGuard<'_, FakeArmState> {
        lock(&self.state)
    }

    /// Sets the controller's error and warning codes (0 clears).
    pub fn inject_codes(&self, error_code: u8, warn_code: u8) {
        let mut s = self.state();
        s.error_code = error_code;
        s.warn_code = warn_code;
    }

    /// A client configuration pointing at this fake (other fields default).
    pub fn config(&self) -> crate::xarm::XArmConfig {
        crate::xarm::XArmConfig {
            host: "127.0.0.1".into(),
            command_port: self.command_addr.port(),
            report_port: self.report_addr.port(),
            io_timeout_ms: 500,
            ..crate::xarm::XArmConfig::default()
        }
    }
}

impl Drop for FakeXArm {
    fn drop(&mut self) {
        self.shutdown.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
