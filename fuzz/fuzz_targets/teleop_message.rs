//! ZeroMQ teleoperation messages (the authors' JSON protocol): requests a follower sends a leader, and
//! replies a leader sends back, with the default limits.
#![no_main]
use fingereye_hw::teleop::{decode_reply, Request, TeleopConfig};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let cfg = TeleopConfig::default();
    let _ = Request::decode(data, 1 << 16);
    for r in [Request::LeapJoints, Request::AllJoints, Request::Init] {
        let _ = decode_reply(r, data, &cfg);
    }
});
