//! Keyline-marker plates: the TacThru-style alternative to a tag array, a printed layout of identical
//! circular markers (a black dot inside a white ring, so that each marker stands out against
//! whatever is seen through the plate), read from and written to TOML.
//!
//! Same plate frame as [`crate::layout`]: x right, y down, z away from the camera. Inside the program
//! lengths are metres; the file format uses millimetres:
//!
//! ```toml
//! marker_diameter_mm = 1.2   # the black dot
//! ring_mm = 0.3              # width of the white ring around it
//! [[markers]]
//! x_mm = -10.5
//! y_mm = -8.75
//! ```
//!
//! Markers carry no identity: a pipeline reading them has to associate them frame to frame
//! (`fingereye-sense`'s `keyline` baseline does so by nearest neighbour).

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Isometry3, Point3, Vector2};
use serde::Deserialize;

use crate::error::TagError;
use crate::lens::Lens;

/// A plate's marker layout: dot and ring size and each marker's centre.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerLayout {
    /// Diameter of the black dot (m).
    pub diameter: f64,
    /// Width of the white ring around the dot (m).
    pub ring: f64,
    /// Marker centres in the plate frame (m), in file order.
    pub markers: Vec<Vector2<f64>>,
}

/// The file format's top level.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MarkerDoc {
    marker_diameter_mm: f64,
    ring_mm: f64,
    markers: Vec<MarkerEntry>,
}

/// One `[[markers]]` entry.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MarkerEntry {
    x_mm: f64,
    y_mm: f64,
}

/// Fewest markers a layout may have: a plate pose from points needs at least four.
pub const MIN_MARKERS: usize = 4;

impl MarkerLayout {
    /// The built-in keyline plate: 7 × 6 markers at a 3.5 mm pitch over the area the built-in tag
    /// array covers (x ±10.5 mm, y ±8.75 mm), 1.2 mm dots in 0.3 mm rings.
    pub fn keyline_default() -> Self {
        let pitch = 3.5e-3;
        let markers = (0..6)
            .flat_map(|row| {
                (0..7).map(move |col| {
                    Vector2::new(
                        (f64::from(col) - 3.0) * pitch,
                        (f64::from(row) - 2.5) * pitch,
                    )
                })
            })
            .collect();
        Self {
            diameter: 1.2e-3,
            ring: 0.3e-3,
            markers,
        }
    }

    /// Outer radius of a marker: dot and ring (m).
    pub fn outer_radius(&self) -> f64 {
        self.diameter / 2.0 + self.ring
    }

    /// Parses a layout from TOML (see the module documentation) and validates it.
    pub fn from_toml_str(s: &str) -> Result<Self, TagError> {
        let doc: MarkerDoc = toml::from_str(s).map_err(|e| TagError::Parse {
            what: "marker layout TOML",
            source: Box::new(e),
        })?;
        let layout = Self {
            diameter: doc.marker_diameter_mm / 1000.0,
            ring: doc.ring_mm / 1000.0,
            markers: doc
                .markers
                .iter()
                .map(|m| Vector2::new(m.x_mm / 1000.0, m.y_mm / 1000.0))
                .collect(),
        };
        layout.validate()?;
        Ok(layout)
    }

    /// Reads a marker layout TOML file.
    pub fn load(path: &Path) -> Result<Self, TagError> {
        crate::error::parse_file(path, Self::from_toml_str)
    }

    /// The layout in the file format, with a header explaining it; it parses back to an equal layout.
    pub fn to_toml_string(&self) -> String {
        let mut s = String::from(
            "# FingerEye keyline-marker plate layout: black dots in white rings.\n\
             # Plate frame: x right, y down, z away from the camera; lengths in mm.\n",
        );
        let _ = writeln!(
            s,
            "marker_diameter_mm = {}\nring_mm = {}",
            mm(self.diameter),
            mm(self.ring)
        );
        for m in &self.markers {
            let _ = write!(s, "\n[[markers]]\nx_mm = {}\ny_mm = {}\n", mm(m.x), mm(m.y));
        }
        s
    }

    /// Checks the layout: finite values, 0 < diameter < 100 mm, 0 ≤ ring < 100 mm, at least
    /// [`MIN_MARKERS`] markers, and no two markers (dot and ring) overlapping.
    pub fn validate(&self) -> Result<(), TagError> {
        let invalid = |field: String, value: f64, rule: &'static str| {
            Err(TagError::Invalid {
                field,
                value: format!("{} mm", mm(value)),
                rule,
            })
        };
        if !(self.diameter.is_finite() && self.diameter > 0.0 && self.diameter < 0.1) {
            return invalid(
                "marker_diameter_mm".to_owned(),
                self.diameter,
                "must be positive and below 100 mm",
            );
        }
        if !(self.ring.is_finite() && self.ring >= 0.0 && self.ring < 0.1) {
            return invalid("ring_mm".to_owned(), self.ring, "must be 0 to 100 mm");
        }
        if self.markers.len() < MIN_MARKERS {
            return Err(TagError::Invalid {
                field: "markers".to_owned(),
                value: format!("{} markers", self.markers.len()),
                rule: "must hold at least 4 markers",
            });
        }
        for (i, m) in self.markers.iter().enumerate() {
            for (name, v) in [("x_mm", m.x), ("y_mm", m.y)] {
                if !v.is_finite() {
                    return invalid(format!("markers[{i}].{name}"), v, "must be finite");
                }
            }
        }
        let min = 2.0 * self.outer_radius();
        // Quadratic, but layouts hold tens of markers and this runs once per load or render.
        for (i, a) in self.markers.iter().enumerate() {
            for (j, b) in self.markers[..i].iter().enumerate() {
                let d = (a - b).norm();
                if d < min {
                    return Err(TagError::MarkerOverlap {
                        a: j,
                        b: i,
                        distance_mm: d * 1000.0,
                        min_mm: min * 1000.0,
                    });
                }
            }
        }
        Ok(())
    }
}

/// Ground truth: each marker's centre projected to pixels (OpenCV convention), with whether the whole
/// marker (dot and ring) lies inside the image; NaN / not inside behind the camera or beyond the lens's
/// field. The centre's projection, not the imaged dot's centroid: under perspective the two differ by
/// a small fraction of a pixel for markers of this size.
pub fn project_markers(
    lens: &dyn Lens,
    camera_from_plate: &Isometry3<f64>,
    layout: &MarkerLayout,
) -> Vec<(Vector2<f64>, bool)> {
    let (wf, hf) = (f64::from(lens.width()), f64::from(lens.height()));
    let project = |p: Vector2<f64>| {
        let xc = camera_from_plate * Point3::new(p.x, p.y, 0.0);
        if xc.z.is_nan() || xc.z <= 0.0 {
            return None;
        }
        let xn = Vector2::new(xc.x / xc.z, xc.y / xc.z);
        let px = lens.normalized_to_pixel(xn);
        let same_ray = lens
            .pixel_to_normalized(px)
            .is_some_and(|b| (b - xn).norm() <= 1e-6 * (1.0 + xn.norm()));
        same_ray.then_some(px)
    };
    let in_frame =
        |p: &Vector2<f64>| p.x >= -0.5 && p.x <= wf - 0.5 && p.y >= -0.5 && p.y <= hf - 0.5;
    let r = layout.outer_radius();
    layout
        .markers
        .iter()
        .map(|&m| {
            let Some(centre) = project(m) else {
                return (Vector2::repeat(f64::NAN), false);
            };
            let rim = [(r, 0.0), (-r, 0.0), (0.0, r), (0.0, -r)]
                .iter()
                .all(|&(dx, dy)| project(m + Vector2::new(dx, dy)).is_some_and(|p| in_frame(&p)));
            (centre, rim)
        })
        .collect()
}

/// Metres as the file's millimetres, shortest round-tripping form.
fn mm(m: f64) -> String {
    let v = m * 1000.0;
    if v.fract() == 0.0 && v.abs() < 1e15 {
        format!("{v:.1}")
    } else {
        format!("{v}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_layout_is_valid_and_round_trips_through_toml() {
        let layout = MarkerLayout::keyline_default();
        layout.validate().expect("valid");
        assert_eq!(layout.markers.len(), 42);
        let back = MarkerLayout::from_toml_str(&layout.to_toml_string()).expect("parses back");
        assert_eq!(back.diameter, layout.diameter);
        assert_eq!(back.ring, layout.ring);
        for (a, b) in back.markers.iter().zip(&layout.markers) {
            assert!((a - b).norm() < 1e-15, "{a} vs {b}");
        }
    }

    #[test]
    fn bad_layouts_are_refused_with_the_field_named() {
        let bad = |toml: &str| {
            MarkerLayout::from_toml_str(toml)
                .expect_err(toml)
                .to_string()
        };
        let four = "[[markers]]\nx_mm = 0\ny_mm = 0\n[[markers]]\nx_mm = 5\ny_mm = 0\n\
                    [[markers]]\nx_mm = 0\ny_mm = 5\n[[markers]]\nx_mm = 5\ny_mm = 5\n";
        assert!(MarkerLayout::from_toml_str(&format!(
            "marker_diameter_mm = 1.0\nring_mm = 0.5\n{four}"
        ))
        .is_ok());
        assert!(
            bad(&format!("marker_diameter_mm = 0.0\nring_mm = 0.5\n{four}"))
                .contains("marker_diameter_mm")
        );
        assert!(
            bad(&format!("marker_diameter_mm = 1.0\nring_mm = -1\n{four}")).contains("ring_mm")
        );
        // Dots 5 mm apart with 6 mm outer diameters overlap.
        assert!(
            bad(&format!("marker_diameter_mm = 4.0\nring_mm = 1.0\n{four}")).contains("overlap")
        );
        assert!(
            bad("marker_diameter_mm = 1.0\nring_mm = 0.5\n[[markers]]\nx_mm = 0\ny_mm = 0\n")
                .contains("at least 4")
        );
        assert!(bad(&format!(
            "marker_diameter_mm = 1.0\nring_mm = 0.5\ncolour = 1\n{four}"
        ))
        .contains("colour"));
    }

    #[test]
    fn projection_of_a_fronto_parallel_plate_is_the_pinhole_formula() {
        struct Pinhole;
        impl Lens for Pinhole {
            fn width(&self) -> u32 {
                640
            }
            fn height(&self) -> u32 {
                480
            }
            fn normalized_to_pixel(&self, xn: Vector2<f64>) -> Vector2<f64> {
                Vector2::new(200.0 * xn.x + 319.5, 200.0 * xn.y + 239.5)
            }
            fn pixel_to_normalized(&self, p: Vector2<f64>) -> Option<Vector2<f64>> {
                Some(Vector2::new((p.x - 319.5) / 200.0, (p.y - 239.5) / 200.0))
            }
        }
        let layout = MarkerLayout::keyline_default();
        let pose = Isometry3::translation(0.0, 0.0, 0.02);
        for ((px, inside), m) in project_markers(&Pinhole, &pose, &layout)
            .iter()
            .zip(&layout.markers)
        {
            let want = Vector2::new(319.5 + 200.0 * m.x / 0.02, 239.5 + 200.0 * m.y / 0.02);
            assert!((px - want).norm() < 1e-9, "{px} vs {want}");
            assert!(inside);
        }
        // Behind the camera nothing is seen.
        let behind = Isometry3::translation(0.0, 0.0, -0.02);
        assert!(project_markers(&Pinhole, &behind, &layout)
            .iter()
            .all(|(p, inside)| !inside && p.x.is_nan()));
    }
}
