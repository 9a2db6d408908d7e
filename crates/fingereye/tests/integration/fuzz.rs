//! Property tests of the CLI's library path: random and mutated camera, layout and sensor TOML, random
//! encoded and decoded images. Every input gives `Ok` or an `Err` with a message, never a panic; a
//! targeted mutation of a valid file gives an error naming the mutated field.

use fingereye::input_files::{self, Board};
use fingereye::sense_session::Session;
use fingereye_sense::SensorConfig;
use fingereye_tags::BoardLayout;
use image::{GrayImage, ImageEncoder};
use proptest::prelude::*;

/// A valid small camera (so random frames process quickly).
const SMALL_CAMERA: &str = "width = 64\nheight = 48\nfx = 40.0\nfy = 40.0\ncx = 31.5\ncy = 23.5\ndistortion = [-0.1, 0.01, 0.0, 0.0, 0.0]\n";
/// A valid full-size camera.
const CAMERA: &str = "width = 640\nheight = 480\nfx = 190.0\nfy = 190.0\ncx = 319.5\ncy = 239.5\ndistortion = [-0.15, 0.03, 0.0, 0.0, 0.0]\n";

/// The message of an error chain, which must not be empty.
fn message(err: &anyhow::Error) -> String {
    let m = format!("{err:#}");
    assert!(!m.trim().is_empty(), "empty error message");
    m
}

/// A random TOML value, including the awkward ones.
fn toml_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("-inf".to_owned()),
        Just("0".to_owned()),
        Just("-1.0".to_owned()),
        Just("1e308".to_owned()),
        Just("true".to_owned()),
        "[a-z]{0,6}".prop_map(|s| format!("{s:?}")),
        prop::collection::vec(-1.0e3f64..1.0e3, 0..7).prop_map(|v| format!("{v:?}")),
        Just("[]".to_owned()),
        Just("{ a = 1 }".to_owned()),
    ]
}

/// A camera TOML with each key present or absent and a random or sensible value.
fn camera_toml() -> impl Strategy<Value = String> {
    let keys = [
        "width",
        "height",
        "fx",
        "fy",
        "cx",
        "cy",
        "distortion",
        "extra",
    ];
    prop::collection::vec((any::<bool>(), any::<bool>(), toml_value()), keys.len()).prop_map(
        move |entries| {
            let sensible = [
                "64",
                "48",
                "40.0",
                "40.0",
                "31.5",
                "23.5",
                "[-0.1, 0.01, 0.0, 0.0, 0.0]",
                "1",
            ];
            let mut s = String::new();
            for (i, (present, random, v)) in entries.into_iter().enumerate() {
                // The unknown key is rare, so that most cases test the known ones.
                if present && (i < 7 || random) {
                    s.push_str(&format!(
                        "{} = {}\n",
                        keys[i],
                        if random { v } else { sensible[i].to_owned() }
                    ));
                }
            }
            s
        },
    )
}

/// A layout TOML with random family, size and tags.
fn layout_toml() -> impl Strategy<Value = String> {
    let tag = (
        0u32..40,
        -15.0f64..15.0,
        -15.0f64..15.0,
        -4.0f64..4.0,
        prop::option::of(toml_value()),
    );
    (
        prop_oneof![
            Just("\"tag25h9\"".to_owned()),
            Just("\"tag36h11\"".to_owned()),
            toml_value()
        ],
        prop_oneof![Just("2.0".to_owned()), toml_value()],
        prop::collection::vec(tag, 0..8),
    )
        .prop_map(|(family, size, tags)| {
            let mut s = format!("family = {family}\ntag_size_mm = {size}\n");
            for (id, x, y, th, junk) in tags {
                s.push_str(&format!(
                    "\n[[tags]]\nid = {id}\nx_mm = {x}\ny_mm = {y}\ntheta_rad = {th}\n"
                ));
                if let Some(j) = junk {
                    s.push_str(&format!("x_mm = {j}\n")); // a duplicate key: a TOML error
                }
            }
            s
        })
}

/// The default sensor configuration with a few values replaced (or unknown keys added) at random.
fn sensor_toml() -> impl Strategy<Value = String> {
    let default = toml::Value::try_from(SensorConfig::default())
        .ok()
        .and_then(|v| v.as_table().cloned())
        .expect("the default config serialises to a table");
    let mut paths: Vec<(String, String)> = Vec::new();
    for (section, v) in &default {
        match v.as_table() {
            Some(t) => paths.extend(t.keys().map(|k| (section.clone(), k.clone()))),
            None => paths.push((String::new(), section.clone())),
        }
    }
    paths.push(("tracker".to_owned(), "no_such_key".to_owned()));
    paths.push(("no_such_section".to_owned(), "x".to_owned()));
    let n = paths.len();
    prop::collection::vec((0..n, toml_value()), 0..4).prop_map(move |edits| {
        let mut doc = default.clone();
        for (i, v) in edits {
            let (section, key) = &paths[i];
            let Some(value) = format!("v = {v}")
                .parse::<toml::Table>()
                .ok()
                .and_then(|mut t| t.remove("v"))
            else {
                continue;
            };
            if section.is_empty() {
                doc.insert(key.clone(), value);
            } else if let Some(t) = doc
                .entry(section.clone())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
            {
                t.insert(key.clone(), value);
            }
        }
        toml::to_string(&doc).unwrap_or_default()
    })
}

fn small_session() -> Session {
    let camera = input_files::camera_from_str(SMALL_CAMERA).expect("valid camera");
    let board = Board::fingereye_default().expect("default board");
    Session::new(camera, &board, SensorConfig::default()).expect("session")
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn camera_toml_never_panics(text in camera_toml()) {
        if let Err(e) = input_files::camera_from_str(&text) { message(&e); }
    }

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,200}") {
        if let Err(e) = input_files::camera_from_str(&text) { message(&e); }
        if let Err(e) = input_files::board_from_str(&text) { message(&e); }
        if let Err(e) = input_files::sensor_config_from_str(&text) { message(&e); }
    }

    #[test]
    fn layout_toml_never_panics(text in layout_toml()) {
        match input_files::board_from_str(&text) {
            Ok(board) => {
                prop_assert!(!board.layout.tags.is_empty());
                // A valid layout round-trips through its own file format.
                let again = input_files::board_from_str(&board.layout.to_toml_string()).map_err(|e| TestCaseError::fail(format!("{e:#}")))?;
                prop_assert_eq!(again.layout, board.layout);
            }
            Err(e) => { message(&e); }
        }
    }

    #[test]
    fn sensor_config_never_panics(text in sensor_toml()) {
        match input_files::sensor_config_from_str(&text) {
            Ok(cfg) => {
                // A config that validates also builds a sensor.
                let camera = input_files::camera_from_str(SMALL_CAMERA).expect("valid camera");
                let board = Board::fingereye_default().expect("default board");
                if let Err(e) = Session::new(camera, &board, cfg) { message(&e); }
            }
            Err(e) => { message(&e); }
        }
    }

    #[test]
    fn random_cameras_and_images_never_panic(
        w in 0u32..80, h in 0u32..60, fx in -10.0f64..100.0, k1 in -2.0f64..2.0,
        iw in 0u32..80, ih in 0u32..60, seed in any::<u64>(),
    ) {
        let text = format!("width = {w}\nheight = {h}\nfx = {fx}\nfy = {fx}\ncx = {}\ncy = {}\ndistortion = [{k1}, 0.0, 0.0, 0.0, 0.0]\n", f64::from(w) / 2.0, f64::from(h) / 2.0);
        let board = Board::fingereye_default().expect("default board");
        let Ok(camera) = input_files::camera_from_str(&text) else { return Ok(()) };
        let mut session = match Session::new(camera, &board, SensorConfig::default()) {
            Ok(s) => s,
            Err(e) => { message(&e); return Ok(()); }
        };
        let mut state = seed | 1;
        let img = GrayImage::from_fn(iw, ih, |_, _| {
            state ^= state << 13; state ^= state >> 7; state ^= state << 17;
            image::Luma([(state >> 56) as u8])
        });
        for _ in 0..2 {
            match session.process_line("x.png", &img) {
                Ok(line) => prop_assert!(iw == w && ih == h && line.file == "x.png"),
                Err(e) => { let m = message(&e); prop_assert!(iw != w || ih != h, "same-size frame failed: {m}"); }
            }
        }
    }

    #[test]
    fn random_frames_of_the_right_size_give_a_report(seed in any::<u64>(), level in any::<u8>(), blocks in any::<bool>()) {
        let mut session = small_session();
        let mut state = seed | 1;
        let img = GrayImage::from_fn(64, 48, |x, y| {
            state ^= state << 13; state ^= state >> 7; state ^= state << 17;
            let v = if blocks { if (x / 8 + y / 8) % 2 == 0 { level } else { 255 - level } } else { (state >> 56) as u8 };
            image::Luma([v])
        });
        let line = session.process_line("r.png", &img).map_err(|e| TestCaseError::fail(format!("{e:#}")))?;
        prop_assert!(!line.valid || line.pose.is_some());
        let json: serde_json::Value = serde_json::from_str(&line.to_json()).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(&json["file"], "r.png");
    }

    #[test]
    fn random_bytes_as_images_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..300), png_header in any::<bool>()) {
        let mut data = if png_header { b"\x89PNG\r\n\x1a\n".to_vec() } else { Vec::new() };
        data.extend(bytes);
        if let Err(e) = input_files::gray_from_bytes(&data) { message(&e); }
    }

    #[test]
    fn encoded_images_decode_to_grey_of_the_same_size(w in 1u32..40, h in 1u32..40, kind in 0usize..3, fill in any::<u8>()) {
        let mut png = Vec::new();
        let enc = image::codecs::png::PngEncoder::new(&mut png);
        let (color, channels) = [(image::ExtendedColorType::L8, 1), (image::ExtendedColorType::Rgb8, 3), (image::ExtendedColorType::Rgba8, 4)][kind];
        let raw = vec![fill; (w * h * channels) as usize];
        enc.write_image(&raw, w, h, color).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let g = input_files::gray_from_bytes(&png).map_err(|e| TestCaseError::fail(format!("{e:#}")))?;
        prop_assert_eq!(g.dimensions(), (w, h));
    }
}

/// Replaces the first `from` by `to` in `text`, checking that it was there.
fn mutate(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "{from:?} not in the valid file");
    text.replacen(from, to, 1)
}

#[test]
fn camera_mutations_name_the_field() {
    assert!(input_files::camera_from_str(CAMERA).is_ok());
    for (from, to, field) in [
        ("fx = 190.0", "fx = \"a\"", "fx"),
        ("cy = 239.5\n", "", "cy"),
        ("width = 640", "width = -640", "width"),
        ("fy = 190.0", "fy = -1.0", "fy"),
        (
            "[-0.15, 0.03, 0.0, 0.0, 0.0]",
            "[-0.15, 0.03]",
            "distortion",
        ),
        ("height = 480", "height = 0", "height"),
        ("cx = 319.5", "cx = nan", "cx"),
    ] {
        let text = mutate(CAMERA, from, to);
        let err = input_files::camera_from_str(&text).expect_err(&format!("{to:?} must fail"));
        let m = message(&err);
        assert!(
            m.contains(field),
            "mutation {from:?} → {to:?}: the error must name {field:?}: {m}"
        );
    }
}

#[test]
fn layout_mutations_name_the_field() {
    let valid = BoardLayout::fingereye_default().to_toml_string();
    assert!(input_files::board_from_str(&valid).is_ok());
    for (from, to, field) in [
        ("tag_size_mm = 2", "tag_size_mm = \"big\"", "tag_size_mm"),
        ("tag_size_mm = 2", "tag_size_mm = -2", "tag_size_mm"),
        ("family = \"tag25h9\"", "family = \"tag99h1\"", "tag99h1"),
        ("family = \"tag25h9\"", "", "family"),
        ("id = 3\n", "id = 99\n", "tags[3].id"),
        ("id = 3\n", "id = 2\n", "tags[3].id"),
        ("x_mm = -4.5\n", "x_mm = \"left\"\n", "x_mm"),
        ("theta_rad = 0.0\n", "theta_rad = nan\n", "theta_rad"),
    ] {
        let text = mutate(&valid, from, to);
        let err = input_files::board_from_str(&text).expect_err(&format!("{to:?} must fail"));
        let m = message(&err);
        assert!(
            m.contains(field),
            "mutation {from:?} → {to:?}: the error must name {field:?}: {m}"
        );
    }
}

#[test]
fn sensor_config_mutations_name_the_field() {
    assert!(input_files::sensor_config_from_str("").is_ok());
    for (text, field) in [
        ("[tracker]\nsearch_px = -1.0\n", "search_px"),
        ("[quality]\nmax_rms_px = 0.0\n", "max_rms_px"),
        ("[quality]\nmin_tags = 0\n", "min_tags"),
        ("[tracker]\nno_such_key = 1\n", "no_such_key"),
        ("[quality]\nmax_rms_px = \"a\"\n", "max_rms_px"),
    ] {
        let err =
            input_files::sensor_config_from_str(text).expect_err(&format!("{text:?} must fail"));
        let m = message(&err);
        assert!(
            m.contains(field),
            "{text:?}: the error must name {field:?}: {m}"
        );
    }
}
