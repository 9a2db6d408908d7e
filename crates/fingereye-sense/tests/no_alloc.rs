//! The steady tracking loop allocates nothing: after warm-up, frames go through `PlateSensor::process`
//! without a single heap allocation (counted by a wrapping global allocator; this binary holds only
//! this test, so no other thread allocates meanwhile).

#![allow(unsafe_code)] // a counting GlobalAlloc wrapper around System; nothing else is unsafe

use std::{
    alloc::{GlobalAlloc, Layout, System},
    sync::atomic::{AtomicUsize, Ordering},
};

use fingereye_sense::{CameraModel, PlateSensor, SensorConfig, TareReference, TrackMode};
use fingereye_tags::{
    render::{render_plate, RenderOptions},
    BoardLayout, TagFamily,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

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
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for f in &frames[2..] {
        let rep = sensor.process(f).unwrap();
        assert_eq!(rep.mode, TrackMode::Track);
        assert!(rep.valid && rep.deformation.is_some());
    }
    let during = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!(during, 0, "{during} heap allocations in 4 tracked frames");
}
