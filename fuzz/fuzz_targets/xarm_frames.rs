//! Bytes from the xArm's TCP ports: command-port frames (requests and responses) and report-stream frames.
#![no_main]
use fingereye_hw::xarm::{protocol, report};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(Some((_, used))) = protocol::decode_request(data) {
        assert!(used <= data.len());
    }
    if let Ok(Some((_, used))) = protocol::decode_response(data) {
        assert!(used <= data.len());
    }
    let _ = report::parse_report(data);
});
