//! The keyline-marker baseline's steady loop allocates nothing either: after the tare, frames go
//! through `KeylineTracker::measure` without a heap allocation (counted by a wrapping global
//! allocator; this binary holds only this test, so no other thread allocates meanwhile).

#![allow(unsafe_code)] // the counting GlobalAlloc wrapper in support/; nothing else is unsafe

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

use fingereye_sense::{CameraModel, KeylineConfig, KeylineTracker, PlateEstimator};
use fingereye_tags::{
    render::{render_markers, RenderOptions},
    MarkerLayout,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

#[test]
fn steady_keyline_tracking_allocates_nothing() {
    let cam = CameraModel::simulated_tip();
    let layout = MarkerLayout::keyline_default();
    let pose_at = |k: u64| {
        Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 11e-3 - 20e-6 * k as f64),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.02, -0.01, 0.03)),
        )
    };
    let frames: Vec<_> = (0..6)
        .map(|k| {
            render_markers(
                &cam,
                &pose_at(k),
                &layout,
                &RenderOptions {
                    seed: k,
                    ..RenderOptions::default()
                },
            )
            .unwrap()
        })
        .collect();
    let mut tracker =
        KeylineTracker::new(cam, layout, KeylineConfig::default(), pose_at(0)).unwrap();
    tracker.tare(&frames[..2]).unwrap();
    let before = counting_alloc::allocations();
    for f in &frames[2..] {
        assert!(tracker.measure(f).unwrap().is_some());
    }
    let during = counting_alloc::allocations() - before;
    assert_eq!(during, 0, "{during} heap allocations in 4 tracked frames");
}
