//! Bytes from a UVC camera or an `.mjpeg` file: split into JPEG frames at their markers, each decoded into
//! one reused image by the camera's decoder (with the limits a 1080p camera gets, and with a fixed size).
#![no_main]
use fingereye_hw::camera::{split_mjpeg, MjpegDecoder};
use image::RgbImage;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let any = MjpegDecoder::with_limits(1920, 1080);
    let fixed = MjpegDecoder::expecting(640, 480);
    let mut image = RgbImage::new(1, 1);
    for frame in split_mjpeg(data).take(16) {
        if any.decode_into(frame, &mut image).is_ok() {
            assert!(image.width() <= 1920 && image.height() <= 1080);
        }
        if fixed.decode_into(frame, &mut image).is_ok() {
            assert_eq!(image.dimensions(), (640, 480));
        }
    }
});
