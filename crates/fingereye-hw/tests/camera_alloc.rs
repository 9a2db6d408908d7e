//! The decode hot path reuses the frame buffer: decoding a same-size frame into an existing image
//! allocates less than one output frame (what remains is zune-jpeg's own per-call scratch), and the
//! stereo split into existing eyes allocates nothing.

// The counting allocator is the only unsafe code (GlobalAlloc is an unsafe trait).
#![allow(unsafe_code)]

use fingereye_hw::camera::{encode_jpeg, CameraConfig, MjpegDecoder, StereoSplit};
use image::{Rgb, RgbImage};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static BYTES: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        BYTES.fetch_add(layout.size() as u64, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

#[test]
fn decode_and_split_reuse_their_buffers() {
    let (w, h) = (1280u32, 480u32);
    let frame = RgbImage::from_fn(w, h, |x, y| {
        Rgb([(x % 251) as u8, (y % 241) as u8, ((x ^ y) % 239) as u8])
    });
    let jpeg = encode_jpeg(&frame, 85).expect("encoding");
    let decoder = MjpegDecoder::expecting(w, h);
    let mut image = RgbImage::new(0, 0);
    decoder
        .decode_into(&jpeg, &mut image)
        .expect("first decode");
    let split = StereoSplit::from_camera(&CameraConfig::reference_rig()[0]).expect("stereo preset");
    let (mut tip, mut root) = (RgbImage::new(0, 0), RgbImage::new(0, 0));
    split
        .split_into(&image, &mut tip, &mut root)
        .expect("first split");

    let before = BYTES.load(Ordering::Relaxed);
    decoder
        .decode_into(&jpeg, &mut image)
        .expect("second decode");
    let decode_bytes = BYTES.load(Ordering::Relaxed) - before;
    let output_bytes = u64::from(w * h * 3);
    eprintln!(
        "decode of a {w}×{h} frame allocated {decode_bytes} bytes (the frame is {output_bytes})"
    );
    assert!(
        decode_bytes < output_bytes,
        "decode allocated {decode_bytes} bytes ≥ one frame ({output_bytes})"
    );

    let before = BYTES.load(Ordering::Relaxed);
    split
        .split_into(&image, &mut tip, &mut root)
        .expect("second split");
    assert_eq!(
        BYTES.load(Ordering::Relaxed) - before,
        0,
        "the split into existing eyes allocates nothing"
    );
}
