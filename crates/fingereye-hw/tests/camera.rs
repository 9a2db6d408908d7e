//! Camera supervision against the fake camera: pacing and order, injected drops, an unplug that
//! is reported, retried and rejoined with its gap flagged, bad JPEGs, the stereo split, config
//! validation and device lookup in a fake sysfs tree.

use fingereye_hw::camera::fake::FakeCamera;
use fingereye_hw::camera::sysfs::{list_video_nodes, select_nodes};
use fingereye_hw::camera::{
    encode_jpeg, read_mjpeg_file, write_mjpeg_file, CameraConfig, CameraError, CameraStream, Eye,
    Frame, SourceOpener, StereoConfig, StereoSplit, StreamConfig,
};
use image::{Rgb, RgbImage};
use std::path::{Path, PathBuf};
use std::sync::mpsc::Receiver;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A frame whose colour encodes its index `i` (red = 10·i mod 250), so decoded frames can be
/// matched to the JPEG they came from despite compression.
fn coded_image(i: u64, w: u32, h: u32) -> RgbImage {
    RgbImage::from_pixel(
        w,
        h,
        Rgb([(10 * (i % 25)) as u8, 128, 255 - (10 * (i % 25)) as u8]),
    )
}

fn code_of(image: &RgbImage) -> u64 {
    let red = image.get_pixel(image.width() / 2, image.height() / 2)[0];
    ((f64::from(red) / 10.0).round() as u64) % 25
}

fn coded_jpegs(n: u64) -> Vec<Vec<u8>> {
    (0..n)
        .map(|i| encode_jpeg(&coded_image(i, 32, 24), 90).expect("encoding a test JPEG"))
        .collect()
}

fn fast_config() -> StreamConfig {
    StreamConfig {
        retry_interval: Duration::from_millis(40),
        ..StreamConfig::default()
    }
}

/// Collects frames from `rx` until `done` says so or `timeout` passes.
fn collect(
    rx: &Receiver<Arc<Frame>>,
    timeout: Duration,
    mut done: impl FnMut(&[Arc<Frame>]) -> bool,
) -> Vec<Arc<Frame>> {
    let deadline = Instant::now() + timeout;
    let mut frames = Vec::new();
    while !done(&frames) {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        if let Ok(frame) = rx.recv_timeout(left.min(Duration::from_millis(50))) {
            frames.push(frame);
        }
    }
    frames
}

fn temp_dir(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fingereye-camera-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("creating a temp dir");
    dir
}

#[test]
fn frames_arrive_in_order_paced_at_the_set_rate() {
    let fps = 50.0;
    let fake = FakeCamera::from_jpegs("I", coded_jpegs(10), fps).unwrap();
    let period = fake.period_ns();
    let (stream, rx) =
        CameraStream::spawn_with_subscriber("I", Box::new(fake.clone()), fast_config(), 256);
    let start = Instant::now();
    let frames = collect(&rx, Duration::from_secs(20), |f| f.len() >= 25);
    let elapsed = start.elapsed();
    assert_eq!(frames.len(), 25, "status: {:?}", stream.status());
    for (i, frame) in frames.iter().enumerate() {
        assert_eq!(frame.seq, i as u64, "frame {i}: sequence");
        assert_eq!(frame.dropped_before, 0, "frame {i}");
        assert_eq!(
            code_of(&frame.image),
            frame.seq % 10,
            "frame {i}: content is JPEG {}",
            frame.seq % 10
        );
        assert_eq!(frame.image.dimensions(), (32, 24));
        if i > 0 {
            let dt = frame.timestamp_ns - frames[i - 1].timestamp_ns;
            assert_eq!(dt, period, "frame {i}: stamps are one period apart");
        }
    }
    // Deadline pacing: 24 periods (480 ms) cannot pass faster than the clock.
    assert!(
        elapsed >= Duration::from_millis(24 * 20 * 9 / 10),
        "25 frames in {elapsed:?}"
    );
    let now = fingereye_hw::clock::monotonic_ns();
    assert!(
        frames[24].timestamp_ns <= now,
        "stamps are on CLOCK_MONOTONIC, not in the future"
    );
    let status = stream.status();
    assert!(status.connected);
    assert_eq!(
        (status.dropped, status.disconnects, status.reconnects),
        (0, 0, 0)
    );
    assert!(status.gaps.is_empty());
    assert!(stream.latest().is_some_and(|f| f.seq >= 24));
    let newer = stream.wait_newer(Some(frames[24].seq), Duration::from_secs(5));
    assert!(
        newer.is_some_and(|f| f.seq > 24),
        "wait_newer returns a newer frame"
    );
    // A stream shared behind an Arc stops on request; dropping the last handle joins it.
    let shared = Arc::new(stream);
    shared.request_stop();
    let last = shared.latest().map(|f| f.seq);
    assert!(
        shared.wait_newer(last, Duration::from_secs(5)).is_none(),
        "no frames after a stop"
    );
    drop(shared);
    let delivered = fake.delivered();
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(
        fake.delivered(),
        delivered,
        "the fake is not read after the stream is dropped"
    );
}

#[test]
fn injected_drop_shows_in_dropped_before_and_status() {
    let fake = FakeCamera::from_jpegs("T", coded_jpegs(10), 100.0)
        .unwrap()
        .drop_frame(3)
        .drop_frame(7)
        .drop_frame(8);
    let (stream, rx) = CameraStream::spawn_with_subscriber("T", Box::new(fake), fast_config(), 256);
    let frames = collect(&rx, Duration::from_secs(20), |f| {
        f.last().is_some_and(|f| f.seq >= 12)
    });
    let seqs: Vec<u64> = frames.iter().map(|f| f.seq).collect();
    assert_eq!(&seqs[..10], &[0, 1, 2, 4, 5, 6, 9, 10, 11, 12]);
    let dropped: Vec<u64> = frames.iter().map(|f| f.dropped_before).collect();
    assert_eq!(&dropped[..10], &[0, 0, 0, 1, 0, 0, 2, 0, 0, 0]);
    for f in &frames {
        assert_eq!(
            code_of(&f.image),
            f.seq % 10,
            "frame {}: never a repeated image",
            f.seq
        );
    }
    let status = stream.status();
    assert_eq!(status.dropped, 3);
    assert_eq!(status.gaps, vec![(3, 3), (7, 8)]);
    assert_eq!(status.frames, frames.len() as u64);
    stream.stop();
}

#[test]
fn unplug_is_reported_retried_rejoined_and_its_gap_flagged() {
    let fps = 50.0; // 20 ms period
    let fake = FakeCamera::from_jpegs("M", coded_jpegs(10), fps)
        .unwrap()
        .unplug(10, Duration::from_millis(600));
    let handle = fake.clone();
    let (stream, rx) = CameraStream::spawn_with_subscriber("M", Box::new(fake), fast_config(), 512);

    // Up to the unplug.
    let before = collect(&rx, Duration::from_secs(20), |f| f.len() >= 10);
    assert_eq!(
        before.iter().map(|f| f.seq).collect::<Vec<_>>(),
        (0..10).collect::<Vec<_>>()
    );
    // The disconnect is reported while the fake is unplugged.
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut status = stream.status();
    while status.connected && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
        status = stream.status();
    }
    assert!(!status.connected, "status while unplugged: {status:?}");
    assert_eq!(status.disconnects, 1);
    let error = status.last_error.clone().unwrap_or_default();
    assert!(
        error.contains("camera \"M\"")
            && error.contains("disconnected")
            && error.contains("unplugged"),
        "{error}"
    );

    // It rejoins by itself, after failed retries.
    let after = collect(&rx, Duration::from_secs(20), |f| f.len() >= 5);
    assert_eq!(after.len(), 5, "status: {:?}", stream.status());
    let status = stream.status();
    assert!(status.connected, "{status:?}");
    assert_eq!(status.reconnects, 1);
    assert!(
        status.open_failures >= 1,
        "the unplugged fake refused at least one open: {status:?}"
    );
    assert_eq!(handle.opens(), 2);

    // The missed range is flagged as a gap, covering at least the 600 ms unplug (30 frames),
    // and the frames after it are new frames, never repeats.
    let first = &after[0];
    assert!(
        first.seq >= 25,
        "first frame after the replug is {}",
        first.seq
    );
    assert_eq!(first.dropped_before, first.seq - 10);
    assert_eq!(status.gaps, vec![(10, first.seq - 1)]);
    assert_eq!(status.dropped, first.seq - 10);
    let mut all: Vec<&Arc<Frame>> = before.iter().chain(after.iter()).collect();
    all.dedup_by_key(|f| f.seq);
    assert_eq!(all.len(), 15, "no frame delivered twice");
    for pair in all.windows(2) {
        assert!(pair[1].seq > pair[0].seq && pair[1].timestamp_ns > pair[0].timestamp_ns);
    }
    for f in &all {
        assert_eq!(
            code_of(&f.image),
            f.seq % 10,
            "frame {}: content matches its sequence number",
            f.seq
        );
    }
    stream.stop();
}

#[test]
fn garbage_jpeg_is_a_decode_error_for_that_frame() {
    let mut jpegs = coded_jpegs(4);
    jpegs[2] = b"\xFF\xD8 this is not a jpeg \xFF\xD9".to_vec();
    let fake = FakeCamera::from_jpegs("R", jpegs, 100.0)
        .unwrap()
        .looping(false);
    let (stream, rx) = CameraStream::spawn_with_subscriber("R", Box::new(fake), fast_config(), 64);
    let frames = collect(&rx, Duration::from_secs(20), |f| f.len() >= 3);
    assert_eq!(
        frames.iter().map(|f| f.seq).collect::<Vec<_>>(),
        vec![0, 1, 3]
    );
    assert_eq!(frames[2].dropped_before, 1);
    // The non-looping fake then ends its stream.
    assert!(stream
        .wait_newer(Some(3), Duration::from_secs(10))
        .is_none());
    let status = stream.status();
    assert_eq!(status.decode_errors, 1);
    assert_eq!(status.gaps, vec![(2, 2)]);
    assert!(status.ended && !status.connected, "{status:?}");
    let error = status.last_error.unwrap_or_default();
    assert!(error.contains("end of stream after 4 frames"), "{error}");
    stream.stop();
}

#[test]
fn decode_error_message_names_camera_and_frame() {
    let fake = FakeCamera::from_jpegs("W", vec![vec![0xFF, 0xD8, 0x00]], 100.0).unwrap();
    let mut opener: Box<dyn SourceOpener> = Box::new(fake);
    let mut source = opener.open().unwrap();
    let err = source.next_frame().unwrap_err();
    assert!(matches!(err, CameraError::Decode { seq: 0, .. }), "{err:?}");
    assert!(
        err.to_string()
            .starts_with("camera \"W\": frame 0 not decoded: "),
        "{err}"
    );
    assert!(source.describe().contains("1 JPEG frames at 100.00 fps"));
}

#[test]
fn queue_depth_makes_a_slow_reader_lose_the_oldest_frames() {
    let config = CameraConfig {
        name: "slow".into(),
        serial: Some("S".into()),
        width: 32,
        height: 24,
        fps: 100,
        ..CameraConfig::default()
    };
    let mut fake = FakeCamera::from_config(&config, coded_jpegs(10))
        .unwrap()
        .queue_depth(2);
    let mut source = fake.open().unwrap();
    let first = source.next_frame().unwrap();
    assert_eq!(first.seq, 0);
    let period = fake.period_ns();
    // Stall until at least 10 more frames are due (however long the machine takes), then read: of the
    // frames due by then only the newest 2 are still queued, so the read returns the older of those two.
    let due = |t: u64| (t - first.timestamp_ns) / period;
    while due(fingereye_hw::clock::monotonic_ns()) < 10 {
        std::thread::sleep(Duration::from_millis(5));
    }
    let before = fingereye_hw::clock::monotonic_ns();
    let late = source.next_frame().unwrap();
    let after = fingereye_hw::clock::monotonic_ns();
    assert!(
        (due(before) - 1..=due(after) - 1).contains(&late.seq),
        "frames due {}..{} at the read, depth 2: the next frame is {}",
        due(before),
        due(after),
        late.seq
    );
    assert_eq!(late.timestamp_ns, first.timestamp_ns + late.seq * period);
    assert_eq!(code_of(&late.image), late.seq % 10);
    // The other queued frame follows without a gap.
    assert_eq!(source.next_frame().unwrap().seq, late.seq + 1);
    // The configured size is enforced: a 40×30 JPEG is refused.
    let wrong = encode_jpeg(&coded_image(0, 40, 30), 90).unwrap();
    let mut fake = FakeCamera::from_config(&config, vec![wrong]).unwrap();
    let err = fake.open().unwrap().next_frame().unwrap_err();
    assert!(
        err.to_string()
            .ends_with("frame is 40×30, the camera is configured for 32×24"),
        "{err}"
    );
}

#[test]
fn mjpeg_file_round_trip_feeds_the_fake() {
    let dir = temp_dir("mjpeg");
    let path = dir.join("clip.mjpeg");
    let images: Vec<RgbImage> = (0..5).map(|i| coded_image(i, 40, 30)).collect();
    write_mjpeg_file(&path, &images, 90).unwrap();
    assert_eq!(read_mjpeg_file(&path).unwrap().len(), 5);
    let mut fake = FakeCamera::from_mjpeg_file("file", &path, 200.0).unwrap();
    let mut source = fake.open().unwrap();
    let mut frame = Frame::empty();
    for k in 0..7 {
        source.next_frame_into(&mut frame).unwrap();
        assert_eq!((frame.seq, code_of(&frame.image)), (k, k % 5), "frame {k}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn split_fixture() -> RgbImage {
    // A 6×2 stereo frame: pixel (x, y) = [x, y, 7].
    RgbImage::from_fn(6, 2, |x, y| Rgb([x as u8, y as u8, 7]))
}

fn pixels(image: &RgbImage) -> Vec<[u8; 2]> {
    image.pixels().map(|p| [p[0], p[1]]).collect()
}

#[test]
fn stereo_split_order_and_rotation_are_pixel_exact() {
    let frame = split_fixture();
    // Index module: [root, tip], both rotated 180°.
    let index = StereoSplit::new(&StereoConfig {
        left: Eye::Root,
        rotate_180: vec![Eye::Root, Eye::Tip],
    });
    let (mut tip, mut root) = (RgbImage::new(0, 0), RgbImage::new(0, 0));
    index.split_into(&frame, &mut tip, &mut root).unwrap();
    assert_eq!(root.dimensions(), (3, 2));
    // Rotated root = left half read backwards: (2,1) (1,1) (0,1) / (2,0) (1,0) (0,0).
    assert_eq!(
        pixels(&root),
        vec![[2, 1], [1, 1], [0, 1], [2, 0], [1, 0], [0, 0]]
    );
    assert_eq!(
        pixels(&tip),
        vec![[5, 1], [4, 1], [3, 1], [5, 0], [4, 0], [3, 0]]
    );
    // Thumb module: [tip, root], no rotation.
    let thumb = StereoSplit::new(&StereoConfig {
        left: Eye::Tip,
        rotate_180: vec![],
    });
    let ptr = tip.as_raw().as_ptr();
    thumb.split_into(&frame, &mut tip, &mut root).unwrap();
    assert_eq!(
        tip.as_raw().as_ptr(),
        ptr,
        "same-size eyes reuse their buffers"
    );
    assert_eq!(
        pixels(&tip),
        vec![[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]]
    );
    assert_eq!(
        pixels(&root),
        vec![[3, 0], [4, 0], [5, 0], [3, 1], [4, 1], [5, 1]]
    );
    // One eye alone.
    let mut only_tip = RgbImage::new(0, 0);
    index.eye_into(&frame, Eye::Tip, &mut only_tip).unwrap();
    assert_eq!(
        pixels(&only_tip),
        vec![[5, 1], [4, 1], [3, 1], [5, 0], [4, 0], [3, 0]]
    );
    // One eye rotated only.
    let mixed = StereoSplit::new(&StereoConfig {
        left: Eye::Tip,
        rotate_180: vec![Eye::Root],
    });
    let (tip, root) = mixed.split(&frame).unwrap();
    assert_eq!(
        pixels(&tip),
        vec![[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]]
    );
    assert_eq!(
        pixels(&root),
        vec![[5, 1], [4, 1], [3, 1], [5, 0], [4, 0], [3, 0]]
    );
    // An odd width cannot split.
    let err = thumb.split(&RgbImage::new(5, 2)).unwrap_err();
    assert_eq!(
        err.to_string(),
        "stereo split: frame is 5×2; a side-by-side stereo frame needs an even, non-zero width"
    );
    // Reference rig presets give the authors' orders.
    let rig = CameraConfig::reference_rig();
    assert_eq!(StereoSplit::from_camera(&rig[0]), Some(index));
    assert_eq!(StereoSplit::from_camera(&rig[1]), Some(thumb));
}

#[test]
fn config_validation_errors_are_precise() {
    let err = CameraConfig::from_toml_str("name = \"I\"\nusb_port = \"3-8\"\nformat = \"yuyv\"\n")
        .unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("unknown variant `yuyv`") && text.contains("`mjpeg`"),
        "{text}"
    );

    let err = CameraConfig::from_toml_str(
        "name = \"I\"\nusb_port = \"3-8\"\nwidth = 1281\nstereo = { left = \"root\" }\n",
    )
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        "camera \"I\": width = 1281: a stereo frame splits at width/2, so the width must be even"
    );

    let err = CameraConfig::from_toml_str("name = \"wrist\"\nwidth = 640\n").unwrap_err();
    assert_eq!(
        err.to_string(),
        "camera \"wrist\": usb_port = (missing): set `usb_port` (e.g. \"3-8\") or `serial` to find the device; /dev indices are not stable"
    );

    let err = CameraConfig::from_toml_str("name = \"I\"\nserial = \"A1\"\nstereo = { left = \"tip\", rotate_180 = [\"tip\", \"tip\"] }\n")
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "camera \"I\": stereo.rotate_180 = [Tip, Tip]: lists Tip twice"
    );

    let err = CameraConfig::from_toml_str("name = \"I\"\nserial = \"A1\"\nfps = 0\n").unwrap_err();
    assert_eq!(
        err.to_string(),
        "camera \"I\": fps = 0: must be in 1..=1000"
    );

    let err =
        CameraConfig::from_toml_str("name = \"I\"\nserial = \"A1\"\nexposure = 3\n").unwrap_err();
    assert!(
        err.to_string().contains("unknown field `exposure`"),
        "{err}"
    );

    let ok = CameraConfig::from_toml_str(
        "name = \"I\"\nusb_port = \"3-8\"\nstereo = { left = \"root\", rotate_180 = [\"root\", \"tip\"] }\n",
    )
    .unwrap();
    assert_eq!(ok, CameraConfig::reference_rig()[0]);
}

/// Builds a fake sysfs tree: `class/video4linux/videoN` links to
/// `devices/.../usbB/<port>/<port>:1.0/video4linux/videoN`, whose `device` link goes up to the
/// interface; the USB device dir has `idVendor` and optionally `serial`.
fn fake_sysfs(root: &Path, nodes: &[(&str, &str, u32, Option<&str>)]) {
    use std::os::unix::fs::symlink;
    let class = root.join("class/video4linux");
    std::fs::create_dir_all(&class).expect("building the fake sysfs");
    for &(video, port, index, serial) in nodes {
        let usb_dev = root.join("devices/pci0000:00/0000:00:14.0/usb3").join(port);
        let interface = usb_dev.join(format!("{port}:1.0"));
        let node_dir = interface.join("video4linux").join(video);
        std::fs::create_dir_all(&node_dir).expect("building the fake sysfs");
        std::fs::write(usb_dev.join("idVendor"), "0c45\n").expect("building the fake sysfs");
        if let Some(serial) = serial {
            std::fs::write(usb_dev.join("serial"), format!("{serial}\n"))
                .expect("building the fake sysfs");
        }
        std::fs::write(node_dir.join("index"), format!("{index}\n"))
            .expect("building the fake sysfs");
        std::fs::write(node_dir.join("name"), "FingerEye Stereo\n")
            .expect("building the fake sysfs");
        symlink(format!("../../../{port}:1.0"), node_dir.join("device"))
            .expect("building the fake sysfs");
        symlink(&node_dir, class.join(video)).expect("building the fake sysfs");
    }
    // A virtual node without a device link is ignored.
    std::fs::create_dir_all(class.join("video99")).expect("building the fake sysfs");
}

/// On a rig: `FINGEREYE_CAMERA_PORT=3-8 cargo test --release -p fingereye-hw --test camera -- --ignored`.
#[test]
#[ignore = "needs a UVC camera (set FINGEREYE_CAMERA_PORT to its USB port path)"]
fn real_camera_streams_with_driver_stamps() {
    let port = std::env::var("FINGEREYE_CAMERA_PORT").unwrap_or_else(|_| "3-8".to_owned());
    let config = CameraConfig {
        name: "real".into(),
        usb_port: Some(port),
        ..CameraConfig::default()
    };
    let opener = fingereye_hw::camera::uvc::UvcOpener::new(config.clone()).unwrap();
    let (stream, rx) = CameraStream::spawn_with_subscriber(
        "real",
        Box::new(opener),
        StreamConfig::from_camera(&config),
        256,
    );
    let frames = collect(&rx, Duration::from_secs(10), |f| f.len() >= 50);
    let status = stream.status();
    assert_eq!(frames.len(), 50, "{status:?}");
    for pair in frames.windows(2) {
        assert!(pair[1].seq > pair[0].seq && pair[1].timestamp_ns > pair[0].timestamp_ns);
    }
    let now = fingereye_hw::clock::monotonic_ns();
    let age_s = (now - frames[49].timestamp_ns) as f64 * 1e-9;
    assert!(
        age_s < 1.0,
        "driver stamps are on CLOCK_MONOTONIC: newest frame is {age_s} s old"
    );
    assert_eq!(frames[0].image.dimensions(), (config.width, config.height));
    eprintln!("{status:?}");
    stream.stop();
}

#[test]
fn device_lookup_by_usb_port_and_serial_in_a_fake_sysfs() {
    let root = temp_dir("sysfs");
    fake_sysfs(
        &root,
        &[
            ("video0", "3-4", 0, Some("T-123")),
            ("video1", "3-4", 1, Some("T-123")),
            ("video2", "3-8", 1, None),
            ("video3", "3-8", 0, None),
            ("video10", "13-8", 0, Some("X")),
        ],
    );
    let nodes = list_video_nodes(&root, Path::new("/dev")).unwrap();
    let names: Vec<&str> = nodes.iter().map(|n| n.name.as_str()).collect();
    assert_eq!(
        names,
        vec!["video0", "video1", "video2", "video3", "video10"]
    );
    assert_eq!(nodes[0].usb_port.as_deref(), Some("3-4"));
    assert_eq!(nodes[0].serial.as_deref(), Some("T-123"));
    assert_eq!(nodes[0].dev_path, PathBuf::from("/dev/video0"));
    assert_eq!(nodes[0].index, Some(0));
    assert!(
        nodes[0].device_path.ends_with("usb3/3-4/3-4:1.0"),
        "{:?}",
        nodes[0].device_path
    );

    let mut index = CameraConfig::reference_rig().remove(0); // usb_port "3-8"
    let picked = select_nodes(&nodes, &index).unwrap();
    assert_eq!(
        picked.iter().map(|n| n.name.as_str()).collect::<Vec<_>>(),
        vec!["video3", "video2"]
    );

    let thumb = CameraConfig::reference_rig().remove(1); // usb_port "3-4:1.0"
    assert_eq!(select_nodes(&nodes, &thumb).unwrap()[0].name, "video0");

    let by_serial = CameraConfig {
        usb_port: None,
        serial: Some("T-123".into()),
        ..thumb.clone()
    };
    assert_eq!(select_nodes(&nodes, &by_serial).unwrap()[0].name, "video0");

    index.usb_port = Some("3-7".into());
    let err = select_nodes(&nodes, &index).unwrap_err();
    let text = err.to_string();
    assert!(
        text.starts_with("camera \"I\": no V4L2 capture device matches usb_port \"3-7\"; found: /dev/video0 (usb 3-4, serial \"T-123\""),
        "{text}"
    );
    let empty = temp_dir("sysfs-empty");
    assert!(list_video_nodes(&empty, Path::new("/dev"))
        .unwrap()
        .is_empty());
    let _ = std::fs::remove_dir_all(&root);
    let _ = std::fs::remove_dir_all(&empty);
}

#[test]
fn uvc_opener_reports_a_missing_device_through_the_stream() {
    let root = temp_dir("sysfs-none");
    let config = CameraConfig::reference_rig().remove(0);
    let mut opener = fingereye_hw::camera::uvc::UvcOpener::new(config.clone()).unwrap();
    opener.sysfs_root = root.clone();
    let stream = CameraStream::spawn("I", Box::new(opener), fast_config());
    let deadline = Instant::now() + Duration::from_secs(10);
    while stream.status().open_failures < 2 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    let status = stream.status();
    assert!(!status.connected && status.open_failures >= 2, "{status:?}");
    assert_eq!(
        status.last_error.as_deref(),
        Some("camera \"I\": no V4L2 capture device matches usb_port \"3-8\"; found: no video devices")
    );
    stream.stop();

    // A node that sysfs lists but whose device file is missing: the OS error is in the message.
    fake_sysfs(&root, &[("video0", "3-8", 0, None)]);
    let dev_root = root.join("dev");
    let mut opener = fingereye_hw::camera::uvc::UvcOpener::new(config).unwrap();
    opener.sysfs_root = root.clone();
    opener.dev_root = dev_root.clone();
    let stream = CameraStream::spawn("I", Box::new(opener), fast_config());
    let deadline = Instant::now() + Duration::from_secs(10);
    while stream.status().open_failures < 1 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    let error = stream.status().last_error.unwrap_or_default();
    assert_eq!(
        error,
        format!(
            "camera \"I\": opening {:?}: No such file or directory (os error 2)",
            dev_root.join("video0")
        )
    );
    stream.stop();
    let _ = std::fs::remove_dir_all(&root);
}
