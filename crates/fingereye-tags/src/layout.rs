//! Board layouts: where each tag of a plate sits, read from and written to TOML.
//!
//! Plate frame: x right, y down, z away from the camera. A tag's local corners (−h, −h), (+h, −h),
//! (+h, +h), (−h, +h), h = tag size / 2, are the top-left, top-right, bottom-right and bottom-left of its
//! bitmap as the AprilTag reference library draws it; they are rotated by θ about the plate z axis and
//! offset by the tag's centre. Inside the program everything is in metres and radians; the TOML file
//! format uses millimetres (`tag_size_mm`, `x_mm`, `y_mm`) and radians (`theta_rad`).

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use nalgebra::Vector2;
use serde::Deserialize;

use crate::error::TagError;
use crate::family::TagFamily;

/// One tag of a layout: its id and its pose in the plate plane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TagPlacement {
    /// The tag id in the family.
    pub id: u32,
    /// Centre x in the plate frame (m).
    pub x: f64,
    /// Centre y in the plate frame (m).
    pub y: f64,
    /// In-plane rotation about the plate z axis (rad).
    pub theta: f64,
}

/// A plate's tag array: family, tag size and each tag's placement.
#[derive(Clone, Debug, PartialEq)]
pub struct BoardLayout {
    /// The tag family name, e.g. "tag25h9".
    pub family: String,
    /// Edge of the black square (m).
    pub tag_size: f64,
    /// The tags, in file order.
    pub tags: Vec<TagPlacement>,
}

/// The top level of a layout file; tags are checked one by one so that errors can name their index.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LayoutDoc {
    family: String,
    tag_size_mm: f64,
    tags: Vec<toml::Table>,
}

/// Keys of one `[[tags]]` entry.
const TAG_KEYS: [&str; 4] = ["id", "x_mm", "y_mm", "theta_rad"];

/// The built-in FingerEye layout: (id, x mm, y mm), already in the y-down plate frame (reference
/// implementation's `base_settings.yaml`, checked against the authors' sticker artwork).
const FINGEREYE_MM: [(u32, f64, f64); 35] = [
    (0, 0.0, 0.0),
    (1, 4.5, -4.0),
    (2, -4.5, -4.0),
    (3, -4.5, 4.0),
    (4, 4.5, 4.0),
    (5, 10.51, 8.5),
    (6, 7.89, 8.5),
    (7, 5.26, 8.5),
    (8, 2.63, 8.5),
    (9, 0.0, 8.5),
    (10, -2.63, 8.5),
    (11, -5.26, 8.5),
    (12, -7.89, 8.5),
    (13, -10.51, 8.5),
    (14, -10.51, 6.07),
    (15, -10.51, 3.64),
    (16, -10.51, 1.215),
    (17, -10.51, -1.215),
    (18, -10.51, -3.64),
    (19, -10.51, -6.07),
    (20, -10.51, -8.5),
    (21, -7.89, -8.5),
    (22, -5.26, -8.5),
    (23, -2.63, -8.5),
    (24, 0.0, -8.5),
    (25, 2.63, -8.5),
    (26, 5.26, -8.5),
    (27, 7.89, -8.5),
    (28, 10.51, -8.5),
    (29, 10.51, -6.07),
    (30, 10.51, -3.64),
    (31, 10.51, -1.215),
    (32, 10.51, 1.215),
    (33, 10.51, 3.64),
    (34, 10.51, 6.07),
];

/// Millimetres (file format) to metres.
fn mm_to_m(mm: f64) -> f64 {
    mm / 1000.0
}

impl BoardLayout {
    /// The built-in 35-tag FingerEye layout (tag25h9, 2 mm tags, tag 0 at the origin, all upright).
    pub fn fingereye_default() -> Self {
        Self {
            family: "tag25h9".to_owned(),
            tag_size: mm_to_m(2.0),
            tags: FINGEREYE_MM
                .iter()
                .map(|&(id, x, y)| TagPlacement {
                    id,
                    x: mm_to_m(x),
                    y: mm_to_m(y),
                    theta: 0.0,
                })
                .collect(),
        }
    }

    /// Parses a layout from TOML (see the module documentation for the format) and checks what can be
    /// checked without the family: finite values, tag size, at least one tag, unique ids.
    pub fn from_toml_str(s: &str) -> Result<Self, TagError> {
        let doc: LayoutDoc = toml::from_str(s).map_err(|e| TagError::Parse {
            what: "layout TOML",
            source: Box::new(e),
        })?;
        let tags = doc
            .tags
            .iter()
            .enumerate()
            .map(|(i, t)| parse_tag(i, t))
            .collect::<Result<Vec<_>, _>>()?;
        let layout = Self {
            family: doc.family,
            tag_size: mm_to_m(doc.tag_size_mm),
            tags,
        };
        layout.validate_basic()?;
        Ok(layout)
    }

    /// Reads a layout TOML file.
    pub fn load(path: &Path) -> Result<Self, TagError> {
        crate::error::parse_file(path, Self::from_toml_str)
    }

    /// The layout in the TOML file format, with a header explaining the frame; it parses back to an
    /// equal layout.
    pub fn to_toml_string(&self) -> String {
        let mut s = String::new();
        s.push_str(
            "# FingerEye tag-plate layout.\n\
             # Plate frame: x right, y down, z away from the camera; lengths in mm, angles in rad.\n\
             # Each tag's local corners (-h,-h), (+h,-h), (+h,+h), (-h,+h), h = tag_size_mm / 2 (the top-left,\n\
             # top-right, bottom-right and bottom-left of the tag bitmap as the AprilTag library draws it),\n\
             # are rotated by theta_rad about the plate z axis and offset by (x_mm, y_mm).\n",
        );
        // `toml::Value`'s Display quotes and escapes the string as TOML needs.
        let _ = writeln!(s, "family = {}", toml::Value::String(self.family.clone()));
        let _ = writeln!(
            s,
            "tag_size_mm = {}        # edge of the black square",
            fmt_mm(self.tag_size)
        );
        for t in &self.tags {
            let _ = write!(
                s,
                "\n[[tags]]\nid = {}\nx_mm = {}\ny_mm = {}\ntheta_rad = {}\n",
                t.id,
                fmt_mm(t.x),
                fmt_mm(t.y),
                fmt_float(t.theta)
            );
        }
        s
    }

    /// Checks the layout for use with `family`: matching family name, ids the family has, no
    /// duplicate ids, finite values, 0 < tag size < 1 m, at least one tag, no overlapping tags
    /// (centres at least one tag size apart).
    pub fn validate(&self, family: &TagFamily) -> Result<(), TagError> {
        self.validate_basic()?;
        if self.family != family.name {
            return Err(TagError::FamilyMismatch {
                layout: self.family.clone(),
                family: family.name.clone(),
            });
        }
        for (i, t) in self.tags.iter().enumerate() {
            if t.id as usize >= family.codes.len() {
                return Err(TagError::IdOutOfRange {
                    field: format!("tags[{i}].id"),
                    id: t.id,
                    family: family.name.clone(),
                    count: family.codes.len(),
                });
            }
        }
        // Quadratic, but layouts hold tens of tags and this runs once per load.
        for (i, a) in self.tags.iter().enumerate() {
            for b in &self.tags[..i] {
                let d = (a.x - b.x).hypot(a.y - b.y);
                if d < self.tag_size {
                    return Err(TagError::Overlap {
                        a: b.id,
                        b: a.id,
                        distance_mm: d * 1000.0,
                        min_mm: self.tag_size * 1000.0,
                    });
                }
            }
        }
        Ok(())
    }

    /// The placement of tag `id`, if the layout has it.
    pub fn tag(&self, id: u32) -> Option<&TagPlacement> {
        self.tags.iter().find(|t| t.id == id)
    }

    /// The index in `tags` of tag `id`, if the layout has it.
    pub fn index_of(&self, id: u32) -> Option<usize> {
        self.tags.iter().position(|t| t.id == id)
    }

    /// The tag's corners in plate coordinates (m): top-left, top-right, bottom-right, bottom-left.
    pub fn corners(&self, tag: &TagPlacement) -> [Vector2<f64>; 4] {
        let h = self.tag_size / 2.0;
        [(-h, -h), (h, -h), (h, h), (-h, h)]
            .map(|(x, y)| self.local_to_plate(tag, Vector2::new(x, y)))
    }

    /// Tag-local coordinates (m; origin at the tag centre, x along the bitmap's columns, y along its
    /// rows) to plate coordinates (m).
    pub fn local_to_plate(&self, tag: &TagPlacement, local: Vector2<f64>) -> Vector2<f64> {
        let (s, c) = tag.theta.sin_cos();
        Vector2::new(
            tag.x + c * local.x - s * local.y,
            tag.y + s * local.x + c * local.y,
        )
    }

    /// The checks that need no family: finite values, tag size range, at least one tag, unique ids.
    fn validate_basic(&self) -> Result<(), TagError> {
        let invalid = |field: String, value: String, rule: &'static str| {
            Err(TagError::Invalid { field, value, rule })
        };
        if !(self.tag_size.is_finite() && self.tag_size > 0.0 && self.tag_size < 1.0) {
            return invalid(
                "tag_size_mm".to_owned(),
                fmt_value_mm(self.tag_size),
                "must be positive and below 1000 mm",
            );
        }
        if self.tags.is_empty() {
            return invalid(
                "tags".to_owned(),
                "[]".to_owned(),
                "must hold at least one tag",
            );
        }
        let mut seen: HashMap<u32, usize> = HashMap::with_capacity(self.tags.len());
        for (i, t) in self.tags.iter().enumerate() {
            for (name, v, mm) in [
                ("x_mm", t.x, true),
                ("y_mm", t.y, true),
                ("theta_rad", t.theta, false),
            ] {
                if !v.is_finite() {
                    let value = if mm { fmt_value_mm(v) } else { v.to_string() };
                    return invalid(format!("tags[{i}].{name}"), value, "must be finite");
                }
            }
            if let Some(first) = seen.insert(t.id, i) {
                return Err(TagError::Duplicate {
                    field: format!("tags[{i}].id"),
                    value: t.id.to_string(),
                    first: format!("tags[{first}].id"),
                });
            }
        }
        Ok(())
    }
}

/// Reads one `[[tags]]` entry, naming `tags[i].<key>` in every error.
fn parse_tag(i: usize, t: &toml::Table) -> Result<TagPlacement, TagError> {
    if let Some((k, v)) = t.iter().find(|(k, _)| !TAG_KEYS.contains(&k.as_str())) {
        return Err(TagError::Invalid {
            field: format!("tags[{i}].{k}"),
            value: brief(v),
            rule: "unknown key (expected id, x_mm, y_mm, theta_rad)",
        });
    }
    let get = |key: &str| {
        t.get(key).ok_or_else(|| TagError::Invalid {
            field: format!("tags[{i}].{key}"),
            value: "(missing)".to_owned(),
            rule: "is required",
        })
    };
    let number = |key: &str| -> Result<f64, TagError> {
        match get(key)? {
            toml::Value::Float(f) => Ok(*f),
            // Integers are accepted where a float is expected (`x_mm = 0`), as people write them.
            toml::Value::Integer(n) => Ok(*n as f64),
            v => Err(TagError::Invalid {
                field: format!("tags[{i}].{key}"),
                value: brief(v),
                rule: "must be a number",
            }),
        }
    };
    let id = match get("id")? {
        toml::Value::Integer(n) if u32::try_from(*n).is_ok() => *n as u32,
        v => {
            return Err(TagError::Invalid {
                field: format!("tags[{i}].id"),
                value: brief(v),
                rule: "must be an integer from 0 to 4294967295",
            })
        }
    };
    Ok(TagPlacement {
        id,
        x: mm_to_m(number("x_mm")?),
        y: mm_to_m(number("y_mm")?),
        theta: number("theta_rad")?,
    })
}

/// A short TOML rendering of a value for error messages.
fn brief(v: &toml::Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 40 {
        format!("{}…", s.chars().take(40).collect::<String>())
    } else {
        s
    }
}

/// A length in metres shown in mm for an error message.
fn fmt_value_mm(v: f64) -> String {
    (v * 1000.0).to_string()
}

/// A float as a TOML float literal that parses back to the same value.
fn fmt_float(v: f64) -> String {
    if v.is_nan() {
        "nan".to_owned()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.to_owned()
    } else {
        // Debug prints the shortest representation that round-trips, always with a '.' or exponent.
        format!("{v:?}")
    }
}

/// A length in metres as a TOML float in mm, as short as possible while parsing back (÷ 1000) to the
/// very same metres value, so that files stay readable ("10.51", not "10.510000000000002").
fn fmt_mm(v: f64) -> String {
    if !v.is_finite() {
        return fmt_float(v);
    }
    let mm = v * 1000.0;
    for digits in 0..=15usize {
        let s = format!("{mm:.digits$}");
        if s.parse::<f64>().is_ok_and(|p| mm_to_m(p) == v) {
            return if digits == 0 { format!("{s}.0") } else { s };
        }
    }
    fmt_float(mm)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on unexpected errors
mod tests {
    use super::*;
    use crate::test_data::shared_file as data_file;
    use proptest::prelude::*;

    const MINIMAL: &str = r#"
family = "tag25h9"
tag_size_mm = 2.0        # edge of the black square
[[tags]]
id = 0
x_mm = 0.0
y_mm = 0.0
theta_rad = 0.0
[[tags]]
id = 1
x_mm = 3
y_mm = 0.0
theta_rad = 0.5
"#;

    #[test]
    fn default_layout_is_valid() {
        let l = BoardLayout::fingereye_default();
        assert_eq!(l.tags.len(), 35);
        let mut ids: Vec<u32> = l.tags.iter().map(|t| t.id).collect();
        ids.sort_unstable();
        assert_eq!(ids, (0..35).collect::<Vec<_>>());
        l.validate(&TagFamily::tag25h9()).unwrap();
        assert_eq!(l.tag(0).map(|t| (t.x, t.y)), Some((0.0, 0.0)));
        // Tag 1 sits up (negative y) and to the right of tag 0.
        let t1 = l.tag(1).unwrap();
        assert!(t1.x > 0.0 && t1.y < 0.0);
        assert_eq!(l.index_of(34), Some(34));
        assert_eq!(l.index_of(35), None);
    }

    #[test]
    fn toml_round_trip() {
        let l = BoardLayout::fingereye_default();
        let s = l.to_toml_string();
        assert!(s.contains("x_mm = 10.51\n"), "{s}");
        let back = BoardLayout::from_toml_str(&s).unwrap();
        assert_eq!(back.family, l.family);
        assert_eq!(back.tags.len(), l.tags.len());
        assert!((back.tag_size - l.tag_size).abs() < 1e-12);
        for (a, b) in back.tags.iter().zip(&l.tags) {
            assert_eq!(a.id, b.id);
            assert!((a.x - b.x).abs() < 1e-12 && (a.y - b.y).abs() < 1e-12);
            assert!((a.theta - b.theta).abs() < 1e-12);
        }
        // The shortest-digits writer makes it exact for this layout.
        assert_eq!(back, l);

        let odd = BoardLayout {
            family: "tag\"25h9\"".to_owned(),
            tag_size: 1.234_567_890_123_4e-3,
            tags: vec![TagPlacement {
                id: 7,
                x: -1.0e-20,
                y: 0.1 + 0.2,
                theta: -std::f64::consts::PI,
            }],
        };
        let back = BoardLayout::from_toml_str(&odd.to_toml_string()).unwrap();
        assert_eq!(back.family, odd.family);
        assert!((back.tags[0].x - odd.tags[0].x).abs() < 1e-12);
        assert!((back.tags[0].y - odd.tags[0].y).abs() < 1e-12);
        assert_eq!(back.tags[0].theta, odd.tags[0].theta);
    }

    #[test]
    fn minimal_layout_parses() {
        let l = BoardLayout::from_toml_str(MINIMAL).unwrap();
        assert_eq!(l.tags.len(), 2);
        assert_eq!(l.tags[1].x, 0.003);
        assert_eq!(l.tags[1].theta, 0.5);
        let c = l.corners(&l.tags[0]);
        assert_eq!(c[0], Vector2::new(-1e-3, -1e-3));
        assert_eq!(c[2], Vector2::new(1e-3, 1e-3));
    }

    #[test]
    fn shared_layout_matches_ground_truth() {
        let (Some(lp), Some(gp)) = (data_file("layout.toml"), data_file("gt.json")) else {
            return;
        };
        let l = BoardLayout::load(&lp).unwrap();
        assert_eq!(l.tags.len(), 35);
        l.validate(&TagFamily::tag25h9()).unwrap();
        let gt: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(gp).unwrap()).unwrap();
        let pts = &gt["plate"]["object_points"];
        let mut worst = 0.0f64;
        for id in 0..35u32 {
            let c = l.corners(l.tag(id).unwrap());
            for (k, ck) in c.iter().enumerate() {
                let want = &pts[id as usize][k];
                let (wx, wy) = (want[0].as_f64().unwrap(), want[1].as_f64().unwrap());
                worst = worst
                    .max((ck.x * 1000.0 - wx).abs())
                    .max((ck.y * 1000.0 - wy).abs());
            }
        }
        assert!(worst < 1e-9, "corner mismatch {worst} mm");
        let c17 = l.corners(l.tag(17).unwrap());
        let want = &pts[17][0];
        assert!((c17[0].x * 1000.0 - want[0].as_f64().unwrap()).abs() < 1e-9);
    }

    fn err(s: &str) -> String {
        BoardLayout::from_toml_str(s).unwrap_err().to_string()
    }

    #[test]
    fn bad_inputs_name_the_field() {
        let cases: Vec<(String, &str)> = vec![
            (MINIMAL.replace("x_mm = 3\n", ""), "tags[1].x_mm"),
            (
                MINIMAL.replace("x_mm = 3\n", "x_mm = nan\n"),
                "tags[1].x_mm = NaN: must be finite",
            ),
            (
                MINIMAL.replace("x_mm = 3\n", "x_mm = \"3\"\n"),
                "tags[1].x_mm",
            ),
            (
                MINIMAL.replace("theta_rad = 0.5", "theta_rad = inf"),
                "tags[1].theta_rad",
            ),
            (
                MINIMAL.replace("id = 1", "id = 0"),
                "tags[1].id = 0: duplicate of tags[0].id",
            ),
            (MINIMAL.replace("id = 1", "id = -1"), "tags[1].id"),
            (MINIMAL.replace("id = 1", "id = 1.5"), "tags[1].id"),
            (
                MINIMAL.replace("id = 1", "id = 1\ncolour = 3"),
                "tags[1].colour",
            ),
            (MINIMAL.replace("family", "familly"), "familly"),
            (MINIMAL.replace("family = \"tag25h9\"\n", ""), "family"),
            (
                MINIMAL.replace("tag_size_mm = 2.0", "tag_size_mm = 0.0"),
                "tag_size_mm = 0",
            ),
            (
                MINIMAL.replace("tag_size_mm = 2.0", "tag_size_mm = -2.0"),
                "tag_size_mm",
            ),
            (
                MINIMAL.replace("tag_size_mm = 2.0", "tag_size_mm = 2e3"),
                "tag_size_mm",
            ),
            (
                MINIMAL.replace("tag_size_mm = 2.0", "tag_size_mm = \"2\""),
                "tag_size_mm",
            ),
            (
                "family = \"tag25h9\"\ntag_size_mm = 2.0\ntags = []\n".to_owned(),
                "tags",
            ),
            (
                "family = \"tag25h9\"\ntag_size_mm = 2.0\n".to_owned(),
                "tags",
            ),
            ("family = \"tag25h9\n".to_owned(), "line 1"),
        ];
        for (s, want) in cases {
            let e = err(&s);
            assert!(e.contains(want), "error {e:?} should contain {want:?}");
        }
    }

    #[test]
    fn validate_against_family() {
        let f = TagFamily::tag25h9();
        let l = BoardLayout::from_toml_str(&MINIMAL.replace("tag25h9", "tag36h11")).unwrap();
        let e = l.validate(&f).unwrap_err().to_string();
        assert!(e.contains("family") && e.contains("tag36h11"), "{e}");

        let l = BoardLayout::from_toml_str(&MINIMAL.replace("id = 1", "id = 35")).unwrap();
        let e = l.validate(&f).unwrap_err().to_string();
        assert!(e.contains("tags[1].id = 35"), "{e}");

        let l = BoardLayout::from_toml_str(&MINIMAL.replace("x_mm = 3\n", "x_mm = 1.5\n")).unwrap();
        let e = l.validate(&f).unwrap_err().to_string();
        assert!(e.contains("ids 0 and 1 overlap"), "{e}");
    }

    #[test]
    fn load_reports_missing_file_and_path() {
        let p = Path::new("/nonexistent/layout.toml");
        let e = BoardLayout::load(p).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/layout.toml"), "{e}");
    }

    #[test]
    fn local_to_plate_rotates_then_offsets() {
        let l = BoardLayout::fingereye_default();
        let t = TagPlacement {
            id: 0,
            x: 1.0,
            y: 2.0,
            theta: std::f64::consts::FRAC_PI_2,
        };
        let p = l.local_to_plate(&t, Vector2::new(1.0, 0.0));
        assert!((p - Vector2::new(1.0, 3.0)).norm() < 1e-15);
    }

    /// An edit of a valid document: delete `len` chars at `pos`, then insert `text`.
    fn mutate(base: &str, edits: &[(usize, usize, String)]) -> String {
        let mut chars: Vec<char> = base.chars().collect();
        for (pos, len, text) in edits {
            let p = pos % (chars.len() + 1);
            let end = (p + len).min(chars.len());
            chars.splice(p..end, text.chars());
        }
        chars.into_iter().collect()
    }

    fn check_no_panic(s: &str) {
        if let Ok(l) = BoardLayout::from_toml_str(s) {
            let _ = l.validate(&TagFamily::tag25h9());
            let back = BoardLayout::from_toml_str(&l.to_toml_string()).unwrap();
            assert_eq!(back.tags.len(), l.tags.len());
        }
    }

    proptest! {
        #[test]
        fn random_strings_never_panic(s in ".{0,400}") {
            check_no_panic(&s);
        }

        #[test]
        fn mutated_layouts_never_panic(
            edits in prop::collection::vec(
                (0usize..2000, 0usize..8, prop_oneof![
                    Just(String::new()),
                    "[0-9.eE+-]{1,6}",
                    Just("nan".to_owned()),
                    Just("\n[[tags]]\n".to_owned()),
                    Just("=".to_owned()),
                    Just("\"".to_owned()),
                    ".{0,5}",
                ]),
                1..6,
            )
        ) {
            let base = BoardLayout::fingereye_default().to_toml_string();
            check_no_panic(&mutate(&base, &edits));
            check_no_panic(&mutate(MINIMAL, &edits));
        }
    }
}
