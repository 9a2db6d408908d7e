//! The steady tracking loop allocates nothing: after warm-up, frames go through `PlateSensor::process`
//! without a single heap allocation (counted by a wrapping global allocator; this binary holds only
//! this test, so no other thread allocates meanwhile).

#![allow(unsafe_code)] // the counting GlobalAlloc wrapper in support/; nothing else is unsafe

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use fingereye_sense::{CameraModel, PlateSensor, SensorConfig, TareReference, TrackMode};
use fingereye_tags::{
    render::{render_plate, RenderOptions},
    BoardLayout, TagFamily,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

#[test]
fn steady_tracking_allocates_nothing() {
    let cam = CameraModel::simulated_tip();
    let layout = BoardLayout::fingereye_default();
    let family = TagFamily::tag25h9();
    let frames: Vec<_> = (0..6)
        .map(|k| {
            let press = -20e-6 * k as f64;
            let pose = Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 10e-3 + press),
                UnitQuaternion::from_scaled_axis(Vector3::new(0.02, -0.01, 0.03)),
            );
            render_plate(
                &cam,
                &pose,
                &layout,
                &family,
                &RenderOptions {
                    seed: k,
                    ..RenderOptions::default()
                },
            )
            .unwrap()
        })
        .collect();
    let mut sensor = PlateSensor::new(cam, layout, family, SensorConfig::default()).unwrap();
    let mut poses = Vec::new();
    for f in &frames[..2] {
        poses.push(
            sensor
                .process(f)
                .unwrap()
                .pose
                .as_ref()
                .unwrap()
                .camera_from_plate,
        );
    }
    sensor.set_reference(TareReference::from_poses(&poses).unwrap());
    let before = counting_alloc::allocations();
    for f in &frames[2..] {
        let rep = sensor.process(f).unwrap();
        assert_eq!(rep.mode, TrackMode::Track);
        assert!(rep.valid && rep.deformation.is_some());
    }
    let during = counting_alloc::allocations() - before;
    assert_eq!(during, 0, "{during} heap allocations in 4 tracked frames");
}
