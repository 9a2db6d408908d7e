//! The delicate-grasp controller on the twin: each sensed finger stops at its own contact onset on a
//! soft or fragile object resting free on a support, nothing breaks, the grip carries it up in the
//! lift; without the onset stop the fragile object breaks (so the test can fail).

#![allow(clippy::unwrap_used)] // test helpers: a failed setup is a failed test

use fingereye_control::{GraspOutcome, StopHold, StopPolicy};
use fingereye_sense::wrench::WrenchModel;
use fingereye_sense::{ObjectPreset, OnsetPresets};
use fingereye_sim::grasp::{
    builtin_objects, grasp_object, GraspSensing, SoftObject, TwinGrasp, AUTHORS_PERIOD_S,
};
use fingereye_sim::{HandConfig, PlateSpring};

fn hand() -> HandConfig {
    HandConfig::new(PlateSpring::from_model(&WrenchModel::reference()).unwrap())
}

/// The paper's grasp on `object`: per-finger stops, stopped fingers holding their measured joints,
/// true readings with noise σ `noise_m`.
fn per_finger(object: &SoftObject, preset: &ObjectPreset, noise_m: f64) -> TwinGrasp {
    grasp_object(
        &hand(),
        object,
        preset,
        StopPolicy::PerFinger,
        StopHold::Measured,
        GraspSensing::Truth { noise_m },
        1,
    )
    .unwrap()
}

#[test]
fn each_finger_stops_at_onset_and_nothing_breaks() {
    let presets = OnsetPresets::builtin();
    let objects = builtin_objects();
    let names: Vec<&str> = objects.iter().map(|o| o.preset.as_str()).collect();
    // The paper's nine, each with its own preset.
    let mut sorted = names.clone();
    sorted.sort_unstable();
    let mut paper: Vec<&str> = presets.objects.iter().map(|p| p.name.as_str()).collect();
    paper.sort_unstable();
    assert_eq!(sorted, paper);
    for object in objects {
        let preset = presets.get(&object.preset).unwrap();
        let g = per_finger(&object, preset, 0.15e-6);
        println!(
            "{}: outcome {:?}, touch ticks {:?}, stops {:?}, peak force {:?} N",
            object.preset,
            g.report.outcome,
            g.touch_tick,
            g.report
                .fingers
                .iter()
                .map(|f| f.stop_frame)
                .collect::<Vec<_>>(),
            g.peak_force_n
        );
        assert_eq!(g.report.outcome, GraspOutcome::Lifted, "{}", object.preset);
        assert!(!g.broken, "{} broke: {:?}", object.preset, g.peak_force_n);
        for f in g.report.fingers.iter().filter(|f| f.module.is_some()) {
            let onset = f.onset.expect("onset detected");
            // A real onset: the reading that crossed came after the finger touched the object.
            let touch = g.touch_tick[f.module.unwrap()]
                .unwrap_or_else(|| panic!("{} {} never touched", object.preset, f.name));
            assert!(
                onset.frame >= u64::from(touch),
                "{} {}: onset at tick {} before the touch at tick {touch} (a false onset)",
                object.preset,
                f.name,
                onset.frame
            );
            assert!(
                f.stop_frame.is_some(),
                "{} {} did not stop",
                object.preset,
                f.name
            );
            assert!(
                onset.press_depth_m >= preset.threshold_mm * 1e-3,
                "{:?}",
                onset
            );
            // The known answers of the trace the controller saw: the onset is the first tick whose
            // press depth reaches the threshold (debounced over the preset's frames), and the
            // finger's last command is the frame before the tick that completed the detection.
            let thr = preset.threshold_mm * 1e-3;
            let first_above = f
                .press_depth_m
                .iter()
                .position(|&d| d >= thr)
                .expect("the trace crosses the threshold");
            assert_eq!(
                onset.frame as usize, first_above,
                "{} {}: onset frame against the trace's crossing",
                object.preset, f.name
            );
            let debounce = u64::from(preset.debounce_frames.max(1));
            assert_eq!(
                onset.detected_frame - onset.frame,
                debounce - 1,
                "{} {}",
                object.preset,
                f.name
            );
            assert_eq!(
                f.stop_frame.map(u64::from),
                Some(onset.detected_frame - 1),
                "{} {}: the stop frame against the detection",
                object.preset,
                f.name
            );
        }
        assert!(
            g.report.lift_distance_m > 0.05,
            "lift {}",
            g.report.lift_distance_m
        );
        // The object is a free body on its support: only the stopped fingers' grip lifts it.
        assert!(
            g.carried,
            "{} rose {:.1} mm of the {:.0} mm lift",
            object.preset,
            g.object_rise_m * 1e3,
            g.report.lift_distance_m * 1e3
        );
    }
}

#[test]
fn at_20_ms_a_frame_the_fastest_closes_onset_falsely_from_the_plates_own_inertia() {
    // Why the wafer, the balloon and the pencil lead run at the authors' 40 ms: at the nominal 20 ms
    // their tips accelerate so hard that the 4 g plates (740 N/m along the normal) deflect past the
    // threshold before any contact, and the fingers stop short of the object.
    let presets = OnsetPresets::builtin();
    for name in ["wafer", "balloon", "pencil-lead"] {
        let mut object = builtin_objects()
            .into_iter()
            .find(|o| o.preset == name)
            .unwrap();
        assert_eq!(object.control_period_s, Some(AUTHORS_PERIOD_S));
        object.control_period_s = None;
        let preset = presets.get(name).unwrap();
        assert_eq!(preset.control_dt_s, 0.02);
        let g = per_finger(&object, preset, 0.0);
        let false_onsets = g
            .report
            .fingers
            .iter()
            .filter_map(|f| Some((f.onset?, g.touch_tick[f.module?])))
            .filter(|(onset, touch)| touch.is_none_or(|t| onset.frame < u64::from(t)))
            .count();
        assert!(
            false_onsets >= 1,
            "{name}: no false onset at 20 ms (touch ticks {:?})",
            g.touch_tick
        );
        assert!(!g.carried, "{name} was carried after stopping short");
    }
}

#[test]
fn without_the_onset_stop_the_eggshell_cracks() {
    let object = builtin_objects()
        .into_iter()
        .find(|o| o.preset == "eggshell")
        .unwrap();
    let mut preset = OnsetPresets::builtin().get("eggshell").unwrap().clone();
    // A threshold no press reaches: the hand closes to its target.
    preset.threshold_mm = 50.0;
    let g = per_finger(&object, &preset, 0.15e-6);
    assert!(g.broken, "peak {:?} N", g.peak_force_n);
}

#[test]
fn a_stopped_finger_holding_its_measured_position_presses_less_than_one_holding_its_command() {
    // The servo lags its command; a finger told to keep its last command travels on by that lag
    // after the stop. Holding where it was measured stops it where the contact found it.
    let presets = OnsetPresets::builtin();
    for object in builtin_objects() {
        let preset = presets.get(&object.preset).unwrap();
        let peak = |hold| {
            let g = grasp_object(
                &hand(),
                &object,
                preset,
                StopPolicy::PerFinger,
                hold,
                GraspSensing::Truth { noise_m: 0.15e-6 },
                1,
            )
            .unwrap();
            assert_eq!(g.report.outcome, GraspOutcome::Lifted, "{}", object.preset);
            g.peak_force_n
        };
        let (measured, commanded) = (peak(StopHold::Measured), peak(StopHold::LastCommand));
        println!(
            "{}: peak {measured:?} N holding the measured joints, {commanded:?} N holding the command, ratio {:?}",
            object.preset,
            [measured[0] / commanded[0], measured[1] / commanded[1]]
        );
        // Less on every object; on the soft ones (below 1000 N/m) closed over 10 frames or more,
        // whose press goes on longest after the onset, by more than a fifth (measured: grape
        // 0.60–0.65×, seaweed 0.46–0.53×, dessert cup 0.65–0.69×; the balloon's 3-frame close
        // 0.91–0.92×, the chip 0.76×, the wafer 0.80–0.81×, the pencil lead 0.92–0.94×, the stiff
        // eggshell 0.92–0.93× and cone 0.90–0.93×).
        let factor = if object.stiffness_n_per_m < 1000.0 && preset.total_frames >= 10 {
            0.8
        } else {
            1.0
        };
        for (m, c) in measured.iter().zip(&commanded) {
            assert!(
                m < &(factor * c),
                "{}: {measured:?} against {commanded:?}",
                object.preset
            );
        }
    }
}

#[test]
fn the_pipeline_on_rendered_tip_views_reads_what_the_tag_frame_truth_says_and_stops_alike() {
    // The grape with the plates read by the sensing pipeline from 640 × 480 renders of each tip view,
    // against the same grasp read from the tag frame's true press depth without noise.
    let presets = OnsetPresets::builtin();
    let object = builtin_objects()
        .into_iter()
        .find(|o| o.preset == "grape")
        .unwrap();
    let preset = presets.get("grape").unwrap();
    let run = |sensing| {
        grasp_object(
            &hand(),
            &object,
            preset,
            StopPolicy::PerFinger,
            StopHold::Measured,
            sensing,
            1,
        )
        .unwrap()
    };
    let rendered = run(GraspSensing::Rendered);
    let truth = run(GraspSensing::Truth { noise_m: 0.0 });
    assert_eq!(rendered.report.outcome, GraspOutcome::Lifted);
    assert!(!rendered.broken, "{:?}", rendered.peak_force_n);
    for (r, t) in rendered.report.fingers.iter().zip(&truth.report.fingers) {
        if r.module.is_none() {
            continue;
        }
        assert_eq!(r.stop_frame, t.stop_frame, "{}", r.name);
        assert!(r.stop_frame.is_some(), "{} did not stop", r.name);
        let mut diffs: Vec<f64> = r
            .press_depth_m
            .iter()
            .zip(&t.press_depth_m)
            .map(|(a, b)| (a - b).abs())
            .collect();
        assert_eq!(diffs.len(), r.press_depth_m.len());
        assert!(
            diffs.iter().all(|d| d.is_finite()),
            "{}: a lost frame",
            r.name
        );
        diffs.sort_by(f64::total_cmp);
        let (median, worst) = (diffs[diffs.len() / 2], diffs[diffs.len() - 1]);
        println!(
            "{}: rendered against true press depth: median {:.3} µm, worst {:.2} µm over {} frames",
            r.name,
            median * 1e6,
            worst * 1e6,
            diffs.len()
        );
        // Measured: median 0.06 µm, worst 3.4 µm (the frames where the grape hides all but a few tags,
        // against a press of 1 mm). Reading the link frame at the centre of mass instead of the tag
        // frame would be 290 µm off while the plate tilts by 80 mrad.
        assert!(median < 0.5e-6, "{}: median {median:e} m", r.name);
        assert!(worst < 30e-6, "{}: worst {worst:e} m", r.name);
    }
}
