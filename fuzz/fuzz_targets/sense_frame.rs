//! Frames into the sensing pipeline: PNG/JPEG bytes (as `sense` reads files) and raw grey buffers of odd
//! sizes (as cameras hand them), through detection, tracking and PnP on the built-in board.
#![no_main]
use std::sync::Mutex;

use fingereye_sense::{CameraModel, PlateSensor, SensorConfig};
use fingereye_tags::{BoardLayout, TagFamily};
use image::GrayImage;
use libfuzzer_sys::fuzz_target;

/// A FingerEye tip camera (640 × 480, wide lens), so that real frames from the corpus reach tracking and PnP.
const CAMERA: &str = "width = 640\nheight = 480\nfx = 190.0\nfy = 190.0\ncx = 319.5\ncy = 239.5\ndistortion = [-0.15, 0.03, 0.0, 0.0, 0.0]\n";

static SENSOR: Mutex<Option<PlateSensor>> = Mutex::new(None);

fuzz_target!(|data: &[u8]| {
    let mut guard = SENSOR.lock().unwrap_or_else(|e| e.into_inner());
    let sensor = guard.get_or_insert_with(|| {
        let camera = CameraModel::from_toml_str(CAMERA).expect("valid camera");
        PlateSensor::new(
            camera,
            BoardLayout::fingereye_default(),
            TagFamily::tag25h9(),
            SensorConfig::default(),
        )
        .expect("sensor")
    });
    let image = if data.starts_with(b"\x89PNG") || data.starts_with(&[0xFF, 0xD8]) {
        // Encoded bytes, as `sense` reads a file.
        match image::load_from_memory(data) {
            Ok(img) if u64::from(img.width()) * u64::from(img.height()) <= 1 << 22 => img.to_luma8(),
            _ => return,
        }
    } else {
        // A raw buffer whose width comes from its first byte: any size, the camera's own (255) or ones
        // that do not fit it.
        let Some((&w, rest)) = data.split_first() else { return };
        let w = if w == 255 { 640 } else { u32::from(w).max(1) };
        let h = (rest.len() as u32) / w;
        match GrayImage::from_raw(w, h, rest[..(w * h) as usize].to_vec()) {
            Some(g) => g,
            None => return,
        }
    };
    let _ = sensor.process(&image);
});
