//! Demo section 8: the rig made of faithful fakes: recording, a camera unplugged and rejoined, teleoperation.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::channel;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use fingereye_data::Dataset;
use fingereye_episode::rig::LeaderSource;
use fingereye_hw::rig::{RigConfig, RigStreams};

use crate::cmd::hw::{
    auto_commands, fake_operator, print_loop_summary, print_sensing_stats, run_loop,
};

/// Demo section 8: the real-rig loop on the built-in fakes. Two teleoperated episodes at 10 Hz (the
/// second with the index camera unplugged for 0.6 s) into `rig-fake.zarr` in the run folder, validated;
/// jitter, skew and sensing latency; one recorded step's images as `rig_step.png`. Fails when an
/// episode is missing, the dataset does not validate, or the unplug was not rejected and rejoined.
pub fn section(out: &Path) -> Result<serde_json::Value> {
    outln!(
        "\n8. real-rig loop on fakes (leader LEAP Hand over ZeroMQ, follower hand + xArm on emulated controllers, two FingerEye modules and a wrist camera as fake MJPEG cameras, live sensing, 10 Hz recording)"
    );
    let cfg = RigConfig {
        fake: Some(fingereye_hw::rig::FakeSpec::default()),
        ..RigConfig::default()
    };
    let streams = RigStreams::start(&cfg)?;
    let fake = streams.fake.as_ref().context("the fake rig")?;
    let stop = Arc::new(AtomicBool::new(false));
    let operator = fake_operator(fake.leader_bus.clone(), stop.clone());
    let mut actions = LeaderSource(fake.teleop_actions()?);
    let (tx, rx) = channel();
    auto_commands(tx, 2, 2.0);
    // Unplug the index camera during the second episode (starts at about 0.3 + 2.0 + 0.3 s).
    let cam = fake.cameras[0].clone();
    let unplug = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(3300));
        cam.unplug_now(Duration::from_millis(600));
    });
    let ds_path = out.join("rig-fake.zarr");
    let summary = run_loop(
        &cfg,
        &streams,
        "coin",
        Some(&ds_path),
        &mut actions,
        rx,
        None,
    );
    stop.store(true, Ordering::Relaxed);
    let _ = operator.join();
    let _ = unplug.join();
    let summary = summary?;
    print_loop_summary(&summary)?;
    let sensing = streams.sensing().context("sensing")?;
    let stats = sensing.stats();
    print_sensing_stats(&stats)?;
    let status = streams.feeds[0].stream.status();
    outln!(
        "index camera: {} disconnect(s), {} reconnect(s), {} frame(s) never delivered in {} gap(s); {} step(s) rejected while it was away",
        status.disconnects,
        status.reconnects,
        status.dropped,
        status.gaps.len(),
        summary.rejected_stale_camera
    );
    let report = fingereye_data::validate(&ds_path);
    outln!(
        "{}: {} episodes, {} frames, {}",
        ds_path.display(),
        report.episodes,
        report.frames,
        if report.problems.is_empty() {
            "valid".to_string()
        } else {
            format!("{} problem(s)", report.problems.len())
        }
    );
    // One recorded step's images, side by side, each captioned with its camera (the labelled contact
    // sheet the twin's views use).
    let ds = Dataset::open_read_only(&ds_path)?;
    let cams: Vec<String> = ds.spec().cameras.iter().map(|c| c.name.clone()).collect();
    let (w, h) = cfg.record.image_size;
    let mut images = Vec::with_capacity(cams.len());
    for c in &cams {
        let a = ds.read_array(&fingereye_data::keys::rgb(c), 0..1)?;
        if let fingereye_data::Values::U8(px) = a.values {
            if let Some(img) = image::RgbImage::from_raw(w, h, px) {
                images.push((c.clone(), img));
            }
        }
    }
    let tiles: Vec<crate::cmd::render::Tile<'_>> = images
        .iter()
        .map(|(c, img)| crate::cmd::render::Tile {
            label: format!("{c} ({w}×{h})"),
            image: img,
        })
        .collect();
    let sheet = crate::cmd::render::contact_sheet(
        &tiles,
        tiles.len().max(1),
        w.max(1),
        "fake rig: the first recorded step of episode 0, every camera",
        None,
    )?;
    let png = out.join("rig_step.png");
    sheet
        .save(&png)
        .with_context(|| format!("writing {}", png.display()))?;
    outln!("wrote {} ({})", png.display(), cams.join(", "));
    anyhow::ensure!(
        summary.episodes.len() == 2 && summary.ended_by.is_none(),
        "demo sanity: expected 2 saved episodes and no fault, got {} ({:?})",
        summary.episodes.len(),
        summary.ended_by
    );
    anyhow::ensure!(
        report.problems.is_empty(),
        "demo sanity: the recorded dataset has problems: {:?}",
        report.problems
    );
    anyhow::ensure!(
        summary.rejected_stale_camera >= 1 && status.reconnects >= 1,
        "demo sanity: the unplugged camera's steps were not rejected or it did not rejoin"
    );
    Ok(serde_json::json!({
        "episodes": summary.episodes.len(),
        "frames": report.frames,
        "rejected_stale_camera": summary.rejected_stale_camera,
        "jitter_p99_s": summary.jitter.p99_s,
        "skew_p99_s": summary.skew.p99_s,
        "camera_reconnects": status.reconnects,
        "camera_frames_lost": status.dropped,
        "sensing": stats.iter().map(|m| serde_json::json!({
            "module": m.name, "latency_median_s": m.latency_median_s, "latency_p99_s": m.latency_p99_s,
        })).collect::<Vec<_>>(),
    }))
}
