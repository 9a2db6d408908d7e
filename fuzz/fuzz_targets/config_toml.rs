//! Every TOML file a user writes: camera, board layout, sensor, wrench model, cameras of the twin, LEAP
//! Hand, xArm and UVC camera settings (the first byte picks the parser; the rest is the text).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else { return };
    let Ok(text) = std::str::from_utf8(rest) else { return };
    match which % 7 {
        0 => drop(fingereye_sense::CameraModel::from_toml_str(text)),
        1 => drop(fingereye_tags::BoardLayout::from_toml_str(text)),
        2 => drop(fingereye_sense::SensorConfig::from_toml_str(text)),
        3 => drop(fingereye_sense::wrench::WrenchModel::from_toml_str(text)),
        4 => drop(fingereye_hw::dxl::leap::LeapConfig::from_toml(text)),
        5 => drop(fingereye_hw::xarm::config::XArmConfig::from_toml(text)),
        _ => drop(fingereye_hw::camera::CameraConfig::from_toml_str(text)),
    }
});
