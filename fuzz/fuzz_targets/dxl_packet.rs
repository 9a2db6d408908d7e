//! Dynamixel Protocol 2.0 bytes from the LEAP Hand's serial line: the packet and status decoders must
//! return a packet, "need more bytes" or an error, and always consume progress.
#![no_main]
use fingereye_hw::dxl::packet;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut rest = data;
    while !rest.is_empty() {
        match packet::decode(rest) {
            Ok(Some((_, used))) => {
                assert!(used > 0 && used <= rest.len());
                rest = &rest[used..];
            }
            _ => break,
        }
    }
    let _ = packet::decode_status(data);
});
