//! Byte-exact fixtures from the vendor's own code: request, response and report frames laid out as
//! the UFACTORY Python SDK (`xArm-Developer/xArm-Python-SDK`, snapshot
//! `d911319cebc45142613e18086aabb8067b18ab7f`, `SDK_VERSION` 1.18.5) writes and reads them, and
//! checks that our client, encoder, decoder and report parser agree with them byte for byte.
//!
//! Until now the xArm code was tested only against our own fake and by encode-then-decode, so a
//! convention error shared by our encoder and our decoder would have passed. These fixtures were
//! worked out by hand from the SDK sources and then cross-checked by driving the SDK's own
//! `UxbusCmdTcp` against a capturing port and by loading the report frames into its ctypes layouts:
//!
//! - requests: `xarm/core/wrapper/uxbus_cmd_tcp.py: send_modbus_request`: transaction id u16 BE
//!   (the first is 1, then `id % 65535 + 1`), protocol id 0x0002 u16 BE, length u16 BE = 1 +
//!   parameter bytes, the register, then the parameters. The parameters come from the wrapper calls
//!   of `xarm/core/wrapper/uxbus_cmd.py` (u8 lists as they are; fp32 lists little-endian through
//!   `xarm/core/utils/bytes_data.py: from_fp32_list`); register numbers from
//!   `xarm/core/config/x_config.py: XCONF.UxbusReg`;
//! - responses: `uxbus_cmd_tcp.py: recv_modbus_response` and `check_private_protocol`: the same
//!   header with length = 2 + data bytes, the register at byte 6, the state byte at 7 (0x08
//!   invalid, 0x40 error, 0x20 warning, 0x10 not ready), data from byte 8;
//! - reports: `xarm/x3/report.py: _Report30001DataStructure`, `_Report30002DataStructure`,
//!   `_Report30003DataStructure` (packed, size u32 BE, cmd num u16 BE, floats fp32 LE) and the
//!   offsets that `xarm/x3/base.py: _handle_report_data` reads for the "real", normal and rich
//!   ports.
//!
//! Arguments are chosen so that every float is exact in fp32 (0.15, the configured velocity
//! duration, is the one exception; the SDK packs the same nearest fp32, 0x3E19999A).

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Duration;

use fingereye_control::Arm;
use fingereye_hw::xarm::client::{ArmState, Mode};
use fingereye_hw::xarm::protocol::{
    decode_request, decode_response, encode_request, get_f32s, reg, state_flag, Request,
    PROTOCOL_PRIVATE,
};
use fingereye_hw::xarm::report::{
    encode_report, parse_report, port, Report, ReportSplitter, COMMON_LEN,
};
use fingereye_hw::xarm::{XArm, XArmConfig};

// === Request frames ===

/// Joint target of the planned move (rad), and what the recording controller answers to
/// `GET_JOINT_POS`.
const JOINTS: [f32; 7] = [0.5, -0.25, 1.0, 1.5, 0.0, 0.75, -1.0];
/// The servo target: [`JOINTS`] with joint 1 moved by 0.03125 rad (under the 0.05 rad step limit).
const SERVO_TARGET: [f32; 7] = [0.53125, -0.25, 1.0, 1.5, 0.0, 0.75, -1.0];
/// What the recording controller answers to `GET_TCP_POSE`: x, y, z mm; roll, pitch, yaw rad.
const TCP_POSE: [f32; 6] = [400.0, -50.0, 300.0, 3.0, 0.0, -0.5];

/// `uxbus_cmd.py: move_joint([0.5, -0.25, 1.0, 1.5, 0.0, 0.75, -1.0], 0.25, 0.5, 0)`: `set_nfp32`
/// of 10 values (7 joints rad, speed rad/s, acceleration rad/s², time) on `MOVE_JOINT` = 23.
#[rustfmt::skip]
const MOVE_JOINT_T10: [u8; 47] = [
    0x00, 0x0A, 0x00, 0x02, 0x00, 0x29, 0x17, // tid 10, protocol 2, length 41, register 23
    0x00, 0x00, 0x00, 0x3F,                   // joint 1 0.5
    0x00, 0x00, 0x80, 0xBE,                   // joint 2 -0.25
    0x00, 0x00, 0x80, 0x3F,                   // joint 3 1.0
    0x00, 0x00, 0xC0, 0x3F,                   // joint 4 1.5
    0x00, 0x00, 0x00, 0x00,                   // joint 5 0.0
    0x00, 0x00, 0x40, 0x3F,                   // joint 6 0.75
    0x00, 0x00, 0x80, 0xBF,                   // joint 7 -1.0
    0x00, 0x00, 0x80, 0x3E,                   // speed 0.25 rad/s
    0x00, 0x00, 0x00, 0x3F,                   // acceleration 0.5 rad/s²
    0x00, 0x00, 0x00, 0x00,                   // time 0
];

/// `uxbus_cmd.py: move_servoj([0.53125, -0.25, 1.0, 1.5, 0.0, 0.75, -1.0], 0, 0, 0)`: `set_nfp32`
/// of 10 values on `MOVE_SERVOJ` = 29 (speed, acceleration and time are "reserved" in the SDK's
/// `set_servo_angle_j` docs; we send zeros).
#[rustfmt::skip]
const MOVE_SERVOJ_T14: [u8; 47] = [
    0x00, 0x0E, 0x00, 0x02, 0x00, 0x29, 0x1D, // tid 14, protocol 2, length 41, register 29
    0x00, 0x00, 0x08, 0x3F,                   // joint 1 0.53125
    0x00, 0x00, 0x80, 0xBE,                   // joint 2 -0.25
    0x00, 0x00, 0x80, 0x3F,                   // joint 3 1.0
    0x00, 0x00, 0xC0, 0x3F,                   // joint 4 1.5
    0x00, 0x00, 0x00, 0x00,                   // joint 5 0.0
    0x00, 0x00, 0x40, 0x3F,                   // joint 6 0.75
    0x00, 0x00, 0x80, 0xBF,                   // joint 7 -1.0
    0x00, 0x00, 0x00, 0x00,                   // speed 0
    0x00, 0x00, 0x00, 0x00,                   // acceleration 0
    0x00, 0x00, 0x00, 0x00,                   // time 0
];

/// `uxbus_cmd.py: vc_set_linev([15.625, 0, -7.8125, 0, 0, 0.125], 0, 0.15)`:
/// `set_nfp32_with_bytes` on `VC_SET_CARTV` = 82: 6 fp32 (mm/s, rad/s), then the coordinate
/// byte (0 base, 1 tool) and, because duration ≥ 0, the duration as fp32 (s).
#[rustfmt::skip]
const VC_SET_CARTV_T18: [u8; 36] = [
    0x00, 0x12, 0x00, 0x02, 0x00, 0x1E, 0x52, // tid 18, protocol 2, length 30, register 82
    0x00, 0x00, 0x7A, 0x41,                   // vx 15.625 mm/s
    0x00, 0x00, 0x00, 0x00,                   // vy 0
    0x00, 0x00, 0xFA, 0xC0,                   // vz -7.8125 mm/s
    0x00, 0x00, 0x00, 0x00,                   // wx 0
    0x00, 0x00, 0x00, 0x00,                   // wy 0
    0x00, 0x00, 0x00, 0x3E,                   // wz 0.125 rad/s
    0x00,                                     // coordinate: base
    0x9A, 0x99, 0x19, 0x3E,                   // duration 0.15 s
];

/// `uxbus_cmd.py: vc_set_linev([0, 0, 0, 0, 0, 0], 0, 0.15)`: the zero velocity of `Arm::stop`.
#[rustfmt::skip]
const VC_SET_CARTV_ZERO_T19: [u8; 36] = [
    0x00, 0x13, 0x00, 0x02, 0x00, 0x1E, 0x52, // tid 19, protocol 2, length 30, register 82
    0x00, 0x00, 0x00, 0x00,                   // vx
    0x00, 0x00, 0x00, 0x00,                   // vy
    0x00, 0x00, 0x00, 0x00,                   // vz
    0x00, 0x00, 0x00, 0x00,                   // wx
    0x00, 0x00, 0x00, 0x00,                   // wy
    0x00, 0x00, 0x00, 0x00,                   // wz
    0x00,                                     // coordinate: base
    0x9A, 0x99, 0x19, 0x3E,                   // duration 0.15 s
];

/// One request as the SDK sends it.
struct SdkRequest {
    /// The SDK call that produces it (file and function).
    sdk: &'static str,
    /// Its transaction id.
    tid: u16,
    /// Its register, from `x_config.py: XCONF.UxbusReg`.
    register: u8,
    /// The whole frame.
    frame: &'static [u8],
}

/// Every request our client sends, in the order of [`client_sends_the_sdk_request_frames`], with
/// the transaction ids a fresh SDK connection would give them.
const SDK_REQUESTS: [SdkRequest; 24] = [
    SdkRequest {
        sdk: "uxbus_cmd.py: clean_err() -> set_nu8(CLEAN_ERR, 0, 0)",
        tid: 1,
        register: 16,
        frame: &[0x00, 0x01, 0x00, 0x02, 0x00, 0x01, 0x10],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: clean_war() -> set_nu8(CLEAN_WAR, 0, 0)",
        tid: 2,
        register: 17,
        frame: &[0x00, 0x02, 0x00, 0x02, 0x00, 0x01, 0x11],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: motion_en(8, True) -> set_nu8(MOTION_EN, [8, 1], 2)",
        tid: 3,
        register: 11,
        frame: &[0x00, 0x03, 0x00, 0x02, 0x00, 0x03, 0x0B, 0x08, 0x01],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: set_mode(0), detection_param -1 -> set_nu8(SET_MODE, [0], 1)",
        tid: 4,
        register: 19,
        frame: &[0x00, 0x04, 0x00, 0x02, 0x00, 0x02, 0x13, 0x00],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: set_state(0) -> set_nu8(SET_STATE, [0], 1)",
        tid: 5,
        register: 12,
        frame: &[0x00, 0x05, 0x00, 0x02, 0x00, 0x02, 0x0C, 0x00],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: get_state() -> get_nu8(GET_STATE, 1)",
        tid: 6,
        register: 13,
        frame: &[0x00, 0x06, 0x00, 0x02, 0x00, 0x01, 0x0D],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: get_err_code() -> get_nu8(GET_ERROR, 2)",
        tid: 7,
        register: 15,
        frame: &[0x00, 0x07, 0x00, 0x02, 0x00, 0x01, 0x0F],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: get_joint_pos() -> get_nfp32(GET_JOINT_POS, 7)",
        tid: 8,
        register: 42,
        frame: &[0x00, 0x08, 0x00, 0x02, 0x00, 0x01, 0x2A],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: get_tcp_pose() -> get_nfp32(GET_TCP_POSE, 6)",
        tid: 9,
        register: 41,
        frame: &[0x00, 0x09, 0x00, 0x02, 0x00, 0x01, 0x29],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: move_joint(JOINTS, 0.25, 0.5, 0) -> set_nfp32(MOVE_JOINT, .., 10)",
        tid: 10,
        register: 23,
        frame: &MOVE_JOINT_T10,
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: set_mode(1) -> set_nu8(SET_MODE, [1], 1)",
        tid: 11,
        register: 19,
        frame: &[0x00, 0x0B, 0x00, 0x02, 0x00, 0x02, 0x13, 0x01],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: set_state(0) -> set_nu8(SET_STATE, [0], 1)",
        tid: 12,
        register: 12,
        frame: &[0x00, 0x0C, 0x00, 0x02, 0x00, 0x02, 0x0C, 0x00],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: get_joint_pos() -> get_nfp32(GET_JOINT_POS, 7)",
        tid: 13,
        register: 42,
        frame: &[0x00, 0x0D, 0x00, 0x02, 0x00, 0x01, 0x2A],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: move_servoj(SERVO_TARGET, 0, 0, 0) -> set_nfp32(MOVE_SERVOJ, .., 10)",
        tid: 14,
        register: 29,
        frame: &MOVE_SERVOJ_T14,
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: set_mode(5) -> set_nu8(SET_MODE, [5], 1)",
        tid: 15,
        register: 19,
        frame: &[0x00, 0x0F, 0x00, 0x02, 0x00, 0x02, 0x13, 0x05],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: set_state(0) -> set_nu8(SET_STATE, [0], 1)",
        tid: 16,
        register: 12,
        frame: &[0x00, 0x10, 0x00, 0x02, 0x00, 0x02, 0x0C, 0x00],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: get_tcp_pose() -> get_nfp32(GET_TCP_POSE, 6)",
        tid: 17,
        register: 41,
        frame: &[0x00, 0x11, 0x00, 0x02, 0x00, 0x01, 0x29],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: vc_set_linev([15.625, 0, -7.8125, 0, 0, 0.125], 0, 0.15)",
        tid: 18,
        register: 82,
        frame: &VC_SET_CARTV_T18,
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: vc_set_linev([0; 6], 0, 0.15)",
        tid: 19,
        register: 82,
        frame: &VC_SET_CARTV_ZERO_T19,
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: set_state(4) -> set_nu8(SET_STATE, [4], 1)",
        tid: 20,
        register: 12,
        frame: &[0x00, 0x14, 0x00, 0x02, 0x00, 0x02, 0x0C, 0x04],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: set_state(3) -> set_nu8(SET_STATE, [3], 1)",
        tid: 21,
        register: 12,
        frame: &[0x00, 0x15, 0x00, 0x02, 0x00, 0x02, 0x0C, 0x03],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: set_mode(4) -> set_nu8(SET_MODE, [4], 1)",
        tid: 22,
        register: 19,
        frame: &[0x00, 0x16, 0x00, 0x02, 0x00, 0x02, 0x13, 0x04],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: set_mode(2) -> set_nu8(SET_MODE, [2], 1)",
        tid: 23,
        register: 19,
        frame: &[0x00, 0x17, 0x00, 0x02, 0x00, 0x02, 0x13, 0x02],
    },
    SdkRequest {
        sdk: "uxbus_cmd.py: motion_en(8, False) -> set_nu8(MOTION_EN, [8, 0], 2)",
        tid: 24,
        register: 11,
        frame: &[0x00, 0x18, 0x00, 0x02, 0x00, 0x03, 0x0B, 0x08, 0x00],
    },
];

// === Response frames ===

/// A `GET_JOINT_POS` answer as `uxbus_cmd_tcp.py: recv_modbus_response` reads it (length 30 =
/// register + state + 28 data bytes) and `uxbus_cmd.py: get_nfp32` decodes it (7 fp32 LE from
/// byte 8).
#[rustfmt::skip]
const JOINT_POS_ANSWER_T8: [u8; 36] = [
    0x00, 0x08, 0x00, 0x02, 0x00, 0x1E, 0x2A, 0x00, // tid 8, protocol 2, length 30, reg 42, state 0
    0x00, 0x00, 0x00, 0x3F,                         // joint 1 0.5
    0x00, 0x00, 0x80, 0xBE,                         // joint 2 -0.25
    0x00, 0x00, 0x80, 0x3F,                         // joint 3 1.0
    0x00, 0x00, 0xC0, 0x3F,                         // joint 4 1.5
    0x00, 0x00, 0x00, 0x00,                         // joint 5 0.0
    0x00, 0x00, 0x40, 0x3F,                         // joint 6 0.75
    0x00, 0x00, 0x80, 0xBF,                         // joint 7 -1.0
];

/// A `GET_TCP_POSE` answer (`uxbus_cmd.py: get_tcp_pose`, 6 fp32 LE: mm, rad).
#[rustfmt::skip]
const TCP_POSE_ANSWER_T9: [u8; 32] = [
    0x00, 0x09, 0x00, 0x02, 0x00, 0x1A, 0x29, 0x00, // tid 9, protocol 2, length 26, reg 41, state 0
    0x00, 0x00, 0xC8, 0x43,                         // x 400 mm
    0x00, 0x00, 0x48, 0xC2,                         // y -50 mm
    0x00, 0x00, 0x96, 0x43,                         // z 300 mm
    0x00, 0x00, 0x40, 0x40,                         // roll 3 rad
    0x00, 0x00, 0x00, 0x00,                         // pitch 0
    0x00, 0x00, 0x00, 0xBF,                         // yaw -0.5 rad
];

/// A `GET_ERROR` answer with both flags (`check_private_protocol`: 0x40 error, 0x20 warning) and
/// the codes `[error 22, warning 11]` that `uxbus_cmd.py: get_err_code` reads.
const ERR_WARN_ANSWER_T7: [u8; 10] = [0x00, 0x07, 0x00, 0x02, 0x00, 0x04, 0x0F, 0x60, 0x16, 0x0B];
/// A `GET_STATE` answer flagged not ready (0x10), state 4.
const NOT_READY_ANSWER_T6: [u8; 9] = [0x00, 0x06, 0x00, 0x02, 0x00, 0x03, 0x0D, 0x10, 0x04];
/// A `SET_MODE` answer flagged invalid (0x08).
const INVALID_ANSWER_T4: [u8; 8] = [0x00, 0x04, 0x00, 0x02, 0x00, 0x02, 0x13, 0x08];

// === Report frames ===
//
// One report of the arm, written out for each port. Offsets are from the frame start. Bytes 0..87
// are common to all ports (report.py: the first fields of the three structures; base.py:
// `__handle_report_real` and `__handle_report_normal` read state/mode at 4, cmd num at 5..7, angles
// at 7..35, pose at 35..59, torques at 59..87).

// Size fields: the whole frame's length, u32 BE. 87 is the old "real" frame, 135 the real frame
// with its force-torque tail (`_Report30003DataStructure`), 145 the normal frame
// (`_Report30001DataStructure`), 587 the rich frame (`_Report30002DataStructure`).
const SIZE_87: [u8; 4] = [0x00, 0x00, 0x00, 0x57];
const SIZE_135: [u8; 4] = [0x00, 0x00, 0x00, 0x87];
const SIZE_145: [u8; 4] = [0x00, 0x00, 0x00, 0x91];
const SIZE_587: [u8; 4] = [0x00, 0x00, 0x02, 0x4B];

/// Bytes 4..87, the part every port shares.
#[rustfmt::skip]
const REPORT_BODY: [u8; 83] = [
    0x51,                      // 4: state 1 (low nibble), mode 5 (high nibble)
    0x01, 0x02,                // 5: cmd num 258, u16 BE
    0x00, 0x00, 0x00, 0x3E,    // 7: joint 1 0.125 rad
    0x00, 0x00, 0x80, 0xBE,    // 11: joint 2 -0.25 rad
    0x00, 0x00, 0xC0, 0x3E,    // 15: joint 3 0.375 rad
    0x00, 0x00, 0xC0, 0x3F,    // 19: joint 4 1.5 rad
    0x00, 0x00, 0x00, 0xBF,    // 23: joint 5 -0.5 rad
    0x00, 0x00, 0x40, 0x3F,    // 27: joint 6 0.75 rad
    0x00, 0x00, 0xA0, 0xBF,    // 31: joint 7 -1.25 rad
    0x00, 0x40, 0xCE, 0x43,    // 35: tcp x 412.5 mm
    0x00, 0x00, 0x49, 0xC2,    // 39: tcp y -50.25 mm
    0x00, 0x00, 0x96, 0x43,    // 43: tcp z 300.0 mm
    0x00, 0x00, 0x48, 0x40,    // 47: tcp roll 3.125 rad
    0x00, 0x00, 0x80, 0xBD,    // 51: tcp pitch -0.0625 rad
    0x00, 0x00, 0x00, 0x3F,    // 55: tcp yaw 0.5 rad
    0x00, 0x00, 0xC0, 0x3F,    // 59: joint 1 torque 1.5
    0x00, 0x00, 0x00, 0xC0,    // 63: joint 2 torque -2.0
    0x00, 0x00, 0x50, 0x40,    // 67: joint 3 torque 3.25
    0x00, 0x00, 0x00, 0x3F,    // 71: joint 4 torque 0.5
    0x00, 0x00, 0x40, 0xBF,    // 75: joint 5 torque -0.75
    0x00, 0x00, 0x00, 0x3E,    // 79: joint 6 torque 0.125
    0x00, 0x00, 0x80, 0x40,    // 83: joint 7 torque 4.0
];

/// Bytes 87..145 of the normal (30001) and rich (30002) frames: `__handle_report_normal` reads
/// mtbrake, mtable, error and warning codes at 87..91, the TCP offset at 91..115, the TCP load
/// (mass kg, centre of mass mm) at 115..131, the sensitivities at 131..133 and the gravity
/// direction at 133..145.
#[rustfmt::skip]
const REPORT_NORMAL_TAIL: [u8; 58] = [
    0x7F, 0x7F, 0x16, 0x0B,    // 87: mtbrake, mtable (joints 1-7), error 22, warn 11
    0x00, 0x00, 0x00, 0x00,    // 91: tcp offset x 0.0
    0x00, 0x00, 0x00, 0x00,    // 95: tcp offset y 0.0
    0x00, 0x00, 0x2C, 0x43,    // 99: tcp offset z 172.0
    0x00, 0x00, 0x00, 0x00,    // 103: tcp offset roll 0.0
    0x00, 0x00, 0x00, 0x00,    // 107: tcp offset pitch 0.0
    0x00, 0x00, 0x00, 0x00,    // 111: tcp offset yaw 0.0
    0x00, 0x00, 0x40, 0x3F,    // 115: tcp load mass kg 0.75
    0x00, 0x00, 0x00, 0x00,    // 119: tcp load com x 0.0
    0x00, 0x00, 0x00, 0x00,    // 123: tcp load com y 0.0
    0x00, 0x00, 0x40, 0x42,    // 127: tcp load com z 48.0
    0x03, 0x02,                // 131: collision sensitivity 3, teach sensitivity 2
    0x00, 0x00, 0x00, 0x00,    // 133: gravity direction x 0.0
    0x00, 0x00, 0x00, 0x00,    // 137: gravity direction y 0.0
    0x00, 0x00, 0x80, 0xBF,    // 141: gravity direction z -1.0
];

/// Bytes 87..135 of the real (30003) frame: `__handle_report_real` reads the force-torque
/// sensor's external force at 87..111 and raw force at 111..135 (when the frame is ≥ 135 bytes).
/// This port has no error or warning codes.
#[rustfmt::skip]
const REPORT_REAL_FT_TAIL: [u8; 48] = [
    0x00, 0x00, 0xC0, 0x3F,    // 87: ft ext force 0: 1.5
    0x00, 0x00, 0x00, 0xC0,    // 91: ft ext force 1: -2.0
    0x00, 0x00, 0x20, 0x41,    // 95: ft ext force 2: 10.0
    0x00, 0x00, 0x00, 0x3E,    // 99: ft ext force 3: 0.125
    0x00, 0x00, 0x00, 0x00,    // 103: ft ext force 4: 0.0
    0x00, 0x00, 0x80, 0xBE,    // 107: ft ext force 5: -0.25
    0x00, 0x00, 0x20, 0x40,    // 111: ft raw force 0: 2.5
    0x00, 0x00, 0x80, 0xBF,    // 115: ft raw force 1: -1.0
    0x00, 0x00, 0x40, 0x41,    // 119: ft raw force 2: 12.0
    0x00, 0x00, 0x80, 0x3E,    // 123: ft raw force 3: 0.25
    0x00, 0x00, 0x00, 0x00,    // 127: ft raw force 4: 0.0
    0x00, 0x00, 0x00, 0xBF,    // 131: ft raw force 5: -0.5
];

/// Bytes 145..587 of the rich (30002) frame, per `_Report30002DataStructure` (what
/// `__handle_report_rich` reads at the same offsets). We parse none of it; it must not disturb the
/// fields we do parse.
#[rustfmt::skip]
const REPORT_RICH_TAIL: [u8; 442] = [
    0x03, 0x07, 0x00, 0x00, 0x00, 0x00,                  // 145: type 3, axis 7, ids, motor tid/fid
    0x76, 0x32, 0x2E, 0x34, 0x2E, 0x30,                  // 151: version "v2.4.0", NUL-padded to 30
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x7A, 0x44,                              // 181: tcp jerk 1000
    0x00, 0x00, 0x00, 0x3F,                              // 185: tcp min acc 0.5
    0x00, 0x00, 0xFA, 0x44,                              // 189: tcp max acc 2000
    0x00, 0x00, 0x80, 0x3F,                              // 193: tcp min speed 1
    0x00, 0x00, 0x7A, 0x44,                              // 197: tcp max speed 1000
    0x00, 0x00, 0xA0, 0x41,                              // 201: joint jerk 20
    0x00, 0x00, 0x80, 0x3E,                              // 205: joint min acc 0.25
    0x00, 0x00, 0xA0, 0x41,                              // 209: joint max acc 20
    0x00, 0x00, 0x00, 0x3E,                              // 213: joint min speed 0.125
    0x00, 0x00, 0x40, 0x40,                              // 217: joint max speed 3
    0x00, 0x00, 0x00, 0x40,                              // 221: rot jerk 2
    0x00, 0x00, 0x80, 0x40,                              // 225: rot max acc 4
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 229: servo (status, code) × 7
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00,                                          // 243: tgpio status codes
    0x1E, 0x1F, 0x20, 0x21, 0x22, 0x23, 0x24,            // 245: temperatures, i8, °C
    0x00, 0x00, 0x8C, 0x41,                              // 252: target tcp speed 17.5
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 256: target joint speeds × 7
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00,
    0x01, 0x02, 0x03, 0x04,                              // 284: counter 0x01020304, u32 BE
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 288: world offset × 6
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00,                        // 312: io resets, simulation, collision
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 317: collision tool params × 6
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x12, 0xC0, 0x12, 0xC0, 0x12, 0xC0, 0x12, 0xC0,      // 341: joint voltages 48 V, u16 BE cV × 7
    0x12, 0xC0, 0x12, 0xC0, 0x12, 0xC0,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 355: joint currents × 7
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00,
    0x00, 0x00,                                          // 383: cgpio module status, error code
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 385: cgpio io and analog, u16 BE × 8
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 401: cgpio io configs, 4 × 8
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 433: ft ext force, ft raw force
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00,                                                // 481: identification progress
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 482: axis-angle orientation × 3
    0x00, 0x00, 0x00, 0x00,
    0x00, 0x00,                                          // 494: config status bits, reduced mode
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 496: reduced tcp boundary, i16 BE × 6
    0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 508: reduced max tcp/joint speed
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,      // 516: reduced joint limits × 14
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00,                                          // 572: fence mode, collision rebound
    0x00, 0x00, 0x00, 0x00,                              // 574: cgpio alarm code, u32 BE
    0x00, 0x00, 0x00,                                    // 578: switch status, monitor type/state
    0x00, 0x00, 0x00, 0x00, 0x00, 0x00,                  // 581: monitor pos/speed/current, i16 BE
];

// The values `REPORT_BODY` encodes, as our parser should give them (SI units).
const REPORT_JOINTS_RAD: [f64; 7] = [0.125, -0.25, 0.375, 1.5, -0.5, 0.75, -1.25];
const REPORT_TCP_M: [f64; 3] = [0.4125, -0.05025, 0.3];
const REPORT_RPY_RAD: [f64; 3] = [3.125, -0.0625, 0.5];
const REPORT_TORQUES: [f64; 7] = [1.5, -2.0, 3.25, 0.5, -0.75, 0.125, 4.0];

/// Joins a size field and the parts after it, checking that the size counts the whole frame.
fn report_frame(size: [u8; 4], parts: &[&[u8]]) -> Vec<u8> {
    let mut frame = size.to_vec();
    for part in parts {
        frame.extend_from_slice(part);
    }
    assert_eq!(
        frame.len(),
        u32::from_be_bytes(size) as usize,
        "fixture: the size field counts the whole frame"
    );
    frame
}

/// The old 87-byte real frame (port 30003, firmware without the force-torque tail).
fn real_frame_87() -> Vec<u8> {
    report_frame(SIZE_87, &[&REPORT_BODY])
}

/// The 135-byte real frame of `_Report30003DataStructure` (port 30003).
fn real_frame_135() -> Vec<u8> {
    report_frame(SIZE_135, &[&REPORT_BODY, &REPORT_REAL_FT_TAIL])
}

/// The 145-byte normal frame of `_Report30001DataStructure` (port 30001).
fn normal_frame_145() -> Vec<u8> {
    report_frame(SIZE_145, &[&REPORT_BODY, &REPORT_NORMAL_TAIL])
}

/// The 587-byte rich frame of `_Report30002DataStructure` (port 30002).
fn rich_frame_587() -> Vec<u8> {
    report_frame(
        SIZE_587,
        &[&REPORT_BODY, &REPORT_NORMAL_TAIL, &REPORT_RICH_TAIL],
    )
}

/// Checks the fields every port carries.
fn assert_common_fields(r: &Report, size: usize, what: &str) {
    assert_eq!(r.size, size, "{what}: size");
    assert_eq!(
        (r.state, r.mode),
        (1, 5),
        "{what}: state/mode nibbles of byte 4"
    );
    assert_eq!(r.cmd_num, 258, "{what}: cmd num, u16 BE at 5..7");
    assert_eq!(
        r.joints_rad, REPORT_JOINTS_RAD,
        "{what}: joint angles at 7..35"
    );
    for k in 0..3 {
        assert!(
            (r.tcp_position_m[k] - REPORT_TCP_M[k]).abs() < 1e-12,
            "{what}: tcp position {k} at {}: {} m vs {} m",
            35 + 4 * k,
            r.tcp_position_m[k],
            REPORT_TCP_M[k]
        );
    }
    assert_eq!(
        r.tcp_rpy_rad, REPORT_RPY_RAD,
        "{what}: tcp roll/pitch/yaw at 47..59"
    );
    assert_eq!(
        r.torques_nm, REPORT_TORQUES,
        "{what}: joint torques at 59..87"
    );
}

/// Writes `values` as fp32 LE.
fn f32_le(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// The answer the SDK's `recv_modbus_response` expects to `request`: the request's transaction
/// and protocol ids, length = 2 + data, the register, state 0, then the data. Built here by hand
/// (not with our encoder) from the SDK's register numbers.
fn sdk_answer(request: &[u8]) -> Vec<u8> {
    let register = request[6];
    let data = match register {
        13 => vec![0],    // GET_STATE: state 0
        15 => vec![0, 0], // GET_ERROR: no error, no warning
        41 => f32_le(&TCP_POSE),
        42 => f32_le(&JOINTS),
        _ => Vec::new(),
    };
    let mut answer = request[..4].to_vec();
    answer.extend_from_slice(&((2 + data.len()) as u16).to_be_bytes());
    answer.extend_from_slice(&[register, 0]);
    answer.extend_from_slice(&data);
    answer
}

/// A one-connection controller on loopback: it keeps every request frame exactly as it arrived
/// (cut by the length field at bytes 4..6) and answers each with [`sdk_answer`].
fn start_recorder() -> (SocketAddr, mpsc::Receiver<Vec<u8>>, JoinHandle<()>) {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind a loopback port");
    let addr = listener.local_addr().expect("local address");
    let (tx, rx) = mpsc::channel();
    let thread = std::thread::spawn(move || {
        let Ok((mut stream, _)) = listener.accept() else {
            return;
        };
        let _ = stream.set_read_timeout(Some(Duration::from_secs(5)));
        let mut buf: Vec<u8> = Vec::new();
        let mut chunk = [0u8; 256];
        loop {
            while buf.len() >= 6 {
                let len = 6 + usize::from(u16::from_be_bytes([buf[4], buf[5]]));
                if buf.len() < len {
                    break;
                }
                let frame: Vec<u8> = buf.drain(..len).collect();
                let answer = sdk_answer(&frame);
                if tx.send(frame).is_err() || stream.write_all(&answer).is_err() {
                    return;
                }
            }
            match stream.read(&mut chunk) {
                Ok(0) | Err(_) => return,
                Ok(n) => buf.extend_from_slice(&chunk[..n]),
            }
        }
    });
    (addr, rx, thread)
}

// === Tests ===

#[test]
fn register_numbers_ports_and_flags_match_the_sdk() {
    // x_config.py: XCONF.UxbusReg.
    for (name, ours, sdk) in [
        ("MOTION_EN", reg::MOTION_EN, 11),
        ("SET_STATE", reg::SET_STATE, 12),
        ("GET_STATE", reg::GET_STATE, 13),
        ("GET_ERROR", reg::GET_ERROR, 15),
        ("CLEAN_ERR", reg::CLEAN_ERR, 16),
        ("CLEAN_WAR", reg::CLEAN_WAR, 17),
        ("SET_MODE", reg::SET_MODE, 19),
        ("MOVE_JOINT", reg::MOVE_JOINT, 23),
        ("MOVE_SERVOJ", reg::MOVE_SERVOJ, 29),
        ("GET_TCP_POSE", reg::GET_TCP_POSE, 41),
        ("GET_JOINT_POS", reg::GET_JOINT_POS, 42),
        ("VC_SET_CARTV", reg::VC_SET_CARTV, 82),
    ] {
        assert_eq!(ours, sdk, "register {name}: ours {ours}, SDK {sdk}");
    }
    // uxbus_cmd_tcp.py: PRIVATE_MODBUS_TCP_PROTOCOL.
    assert_eq!(PROTOCOL_PRIVATE, 0x0002);
    // x_config.py: XCONF.SocketConf.TCP_REPORT_{NORM,RICH,REAL}_PORT.
    assert_eq!(
        (port::NORMAL, port::RICH, port::REAL),
        (30001, 30002, 30003)
    );
    // uxbus_cmd_tcp.py: check_private_protocol.
    assert_eq!(
        (
            state_flag::NOT_READY,
            state_flag::INVALID,
            state_flag::ERROR,
            state_flag::WARNING
        ),
        (0x10, 0x08, 0x40, 0x20)
    );
}

#[test]
fn encode_request_reproduces_every_sdk_request() {
    for r in &SDK_REQUESTS {
        let params = &r.frame[7..];
        assert_eq!(
            encode_request(r.tid, r.register, params),
            r.frame,
            "{}: our encoder vs the SDK's frame",
            r.sdk
        );
        let decoded = decode_request(r.frame).expect("a valid frame");
        assert_eq!(
            decoded,
            Some((
                Request {
                    transaction_id: r.tid,
                    register: r.register,
                    params: params.to_vec(),
                },
                r.frame.len()
            )),
            "{}: our decoder",
            r.sdk
        );
    }
}

#[test]
fn client_sends_the_sdk_request_frames() {
    let (addr, frames, recorder) = start_recorder();
    let cfg = XArmConfig {
        host: "127.0.0.1".into(),
        command_port: addr.port(),
        ..XArmConfig::default()
    };
    let mut arm = XArm::connect(cfg).expect("connect to the recorder");
    arm.clean_error().expect("clean error");
    arm.clean_warn().expect("clean warning");
    arm.motion_enable(true).expect("enable");
    arm.set_mode(Mode::Position).expect("mode 0");
    arm.set_state(ArmState::Start).expect("start");
    assert_eq!(arm.get_state().expect("state"), 0);
    assert_eq!(arm.error_warn().expect("codes"), (0, 0));
    assert_eq!(
        arm.joint_positions().expect("joints"),
        JOINTS.map(f64::from),
        "joints decoded from the SDK-layout answer"
    );
    let (p, rpy) = arm.tcp_pose().expect("pose");
    for k in 0..3 {
        assert!(
            (p[k] - f64::from(TCP_POSE[k]) * 1e-3).abs() < 1e-12,
            "{p:?}"
        );
        assert_eq!(rpy[k], f64::from(TCP_POSE[3 + k]), "{rpy:?}");
    }
    arm.move_joints(&JOINTS.map(f64::from), 0.25, 0.5)
        .expect("move joints");
    arm.set_mode(Mode::Servo).expect("mode 1");
    arm.set_state(ArmState::Start).expect("start");
    // The first servo target after a mode change reads the joints first (the step check).
    arm.servo_joints(&SERVO_TARGET.map(f64::from))
        .expect("servo target");
    arm.set_mode(Mode::CartesianVelocity).expect("mode 5");
    arm.set_state(ArmState::Start).expect("start");
    // A moving velocity reads the TCP pose first (the workspace check).
    arm.cartesian_velocity([0.015625, 0.0, -0.0078125], [0.0, 0.0, 0.125])
        .expect("velocity");
    Arm::stop(&mut arm).expect("zero velocity");
    arm.stop_arm().expect("stop");
    arm.set_state(ArmState::Pause).expect("pause");
    arm.set_mode(Mode::JointVelocity).expect("mode 4");
    arm.set_mode(Mode::Manual).expect("mode 2");
    arm.motion_enable(false).expect("disable");
    drop(arm);
    recorder.join().expect("the recorder thread ends");

    let got: Vec<Vec<u8>> = frames.try_iter().collect();
    for (i, (want, sent)) in SDK_REQUESTS.iter().zip(&got).enumerate() {
        assert_eq!(
            sent.as_slice(),
            want.frame,
            "request {} ({}): ours {:02X?}, SDK {:02X?}",
            i + 1,
            want.sdk,
            sent,
            want.frame
        );
    }
    assert_eq!(got.len(), SDK_REQUESTS.len(), "number of requests sent");
}

#[test]
fn responses_in_the_sdk_layout_decode() {
    let (r, used) = decode_response(&JOINT_POS_ANSWER_T8)
        .expect("valid")
        .expect("complete");
    assert_eq!(used, JOINT_POS_ANSWER_T8.len());
    assert_eq!((r.transaction_id, r.register, r.state), (8, 42, 0));
    assert_eq!(get_f32s(&r.data, 7).expect("7 floats"), JOINTS.to_vec());

    let (r, used) = decode_response(&TCP_POSE_ANSWER_T9)
        .expect("valid")
        .expect("complete");
    assert_eq!(used, TCP_POSE_ANSWER_T9.len());
    assert_eq!((r.transaction_id, r.register, r.state), (9, 41, 0));
    assert_eq!(get_f32s(&r.data, 6).expect("6 floats"), TCP_POSE.to_vec());

    let (r, _) = decode_response(&ERR_WARN_ANSWER_T7)
        .expect("valid")
        .expect("complete");
    assert_eq!((r.transaction_id, r.register), (7, 15));
    assert_ne!(r.state & state_flag::ERROR, 0, "error flag");
    assert_ne!(r.state & state_flag::WARNING, 0, "warning flag");
    assert_eq!(r.data, vec![22, 11], "[error code, warning code]");

    let (r, _) = decode_response(&NOT_READY_ANSWER_T6)
        .expect("valid")
        .expect("complete");
    assert_eq!(
        (r.register, r.state & state_flag::NOT_READY, r.data),
        (13, 0x10, vec![4])
    );

    let (r, _) = decode_response(&INVALID_ANSWER_T4)
        .expect("valid")
        .expect("complete");
    assert_eq!(
        (r.register, r.state & state_flag::INVALID, r.data),
        (19, 0x08, vec![])
    );
}

/// Every port's frame parses to the fields it was written with; only the normal and rich frames carry
/// codes. Vendor layout of the real port (report.py: `_Report30003DataStructure`, base.py:
/// `__handle_report_real`): after the torques come the force-torque sensor's external force at
/// 87..111 and raw force at 111..135, so bytes 89 and 90 of a 135-byte frame are the upper half of the
/// external force x (1.5 N: `00 00 C0 3F`), not codes.
#[test]
fn report_frames_parse_every_field_and_codes_only_where_the_port_has_them() {
    for (what, frame, codes) in [
        ("real 87", real_frame_87(), (None, None)),
        ("real 135", real_frame_135(), (None, None)),
        ("normal 145", normal_frame_145(), (Some(22), Some(11))),
        ("rich 587", rich_frame_587(), (Some(22), Some(11))),
    ] {
        let r = parse_report(&frame).expect("a valid frame");
        assert_common_fields(&r, frame.len(), what);
        assert_eq!(
            (r.error_code, r.warn_code),
            codes,
            "{what}: bytes 89/90 are {:#04X}, {:#04X}",
            frame[89],
            frame[90]
        );
    }
}

#[test]
fn splitter_cuts_sdk_report_streams_into_frames() {
    for (what, frame) in [
        ("real 87", real_frame_87()),
        ("real 135", real_frame_135()),
        ("normal 145", normal_frame_145()),
        ("rich 587", rich_frame_587()),
    ] {
        let want = parse_report(&frame).expect("a valid frame");
        let mut stream = frame.clone();
        stream.extend_from_slice(&frame);
        let mut splitter = ReportSplitter::default();
        for chunk in stream.chunks(7) {
            splitter.push(chunk);
        }
        for k in 0..2 {
            let got = splitter
                .next_report()
                .unwrap_or_else(|| panic!("{what}: frame {k} complete"))
                .unwrap_or_else(|e| panic!("{what}: frame {k}: {e}"));
            assert_eq!(got, want, "{what}: frame {k}");
        }
        assert!(splitter.next_report().is_none(), "{what}: nothing left");
    }
}

#[test]
fn our_report_encoder_writes_the_sdk_layout() {
    let report = Report {
        size: 0,
        state: 1,
        mode: 5,
        cmd_num: 258,
        joints_rad: REPORT_JOINTS_RAD,
        tcp_position_m: REPORT_TCP_M,
        tcp_rpy_rad: REPORT_RPY_RAD,
        torques_nm: REPORT_TORQUES,
        error_code: Some(22),
        warn_code: Some(11),
    };
    assert_eq!(
        encode_report(COMMON_LEN, &report),
        real_frame_87(),
        "the 87-byte frame, whole"
    );
    // Our encoder leaves mtbrake/mtable (87, 88) and all past 91 zero; the rest is the SDK's.
    let ours = encode_report(145, &report);
    let sdk = normal_frame_145();
    assert_eq!(ours.len(), sdk.len());
    assert_eq!(ours[..87], sdk[..87], "bytes 0..87");
    assert_eq!(ours[89..91], sdk[89..91], "codes at 89/90");
}
