//! The W+T baseline's tactile maps: per index and thumb fingertip a 64 × 96 grid over the plate's
//! contact face, each cell c = max(0, 1 mm − d) with d the signed distance from the cell to the
//! nearest collision geometry outside the module (negative inside it), so the map is silent until
//! something comes within 1 mm and reads 1 mm + penetration in contact.

use nalgebra::{Point3, Vector3};

use crate::physics::{GeomInfo, GeomKind, State};
use crate::scene::{Scene, FACE_CENTRE};

/// Grid rows (along the face's 30 mm side, local z).
pub const ROWS: usize = 64;
/// Grid columns (along the face's 41.69 mm side, local y).
pub const COLS: usize = 96;
/// Distance at which a cell starts to respond (m).
pub const RANGE: f64 = 1e-3;
/// Half extents of the contact face along local y and z (m).
const FACE_HALF: [f64; 2] = [0.020845, 0.015];

/// A shape that tactile cells measure distance to, in its geom frame.
#[derive(Clone, Debug)]
struct Shape {
    geom: usize,
    kind: GeomKind,
    size: [f64; 3],
}

/// One fingertip's map: `ROWS × COLS` cells, row-major, metres.
#[derive(Clone, Debug, PartialEq)]
pub struct TactileMap {
    /// Module.
    pub module: String,
    /// c per cell (m).
    pub cells: Vec<f32>,
}

impl TactileMap {
    /// Largest cell value (m).
    pub fn max(&self) -> f32 {
        self.cells.iter().copied().fold(0.0, f32::max)
    }

    /// The map as an 8-bit image: 0 → 0, 2 mm (1 mm + 1 mm penetration) → 255.
    pub fn to_image(&self) -> image::GrayImage {
        image::GrayImage::from_fn(COLS as u32, ROWS as u32, |x, y| {
            let c = self.cells[y as usize * COLS + x as usize];
            image::Luma([((c / 2e-3) * 255.0).round().clamp(0.0, 255.0) as u8])
        })
    }
}

/// Computes the maps of the chosen modules (index and thumb by default).
pub struct TactileSensor {
    modules: Vec<(String, usize, Vec<Shape>)>,
    /// Per-shape `geom_from_world` of the state being measured, reused across calls.
    inverses: Vec<nalgebra::Isometry3<f64>>,
}

/// Signed distance from `q` (geom frame) to a primitive; meshes use their bounding box.
fn sdf(kind: GeomKind, s: &[f64; 3], q: &Vector3<f64>) -> f64 {
    match kind {
        GeomKind::Sphere => q.norm() - s[0],
        GeomKind::Capsule => {
            let z = q.z.clamp(-s[1], s[1]);
            (q - Vector3::new(0.0, 0.0, z)).norm() - s[0]
        }
        GeomKind::Cylinder => {
            let dx = q.xy().norm() - s[0];
            let dz = q.z.abs() - s[1];
            dx.max(dz).min(0.0) + Vector3::new(dx.max(0.0), dz.max(0.0), 0.0).norm()
        }
        GeomKind::Ellipsoid => {
            // A first-order distance: exact for spheres, within the axis ratio otherwise.
            let k = Vector3::new(q.x / s[0], q.y / s[1], q.z / s[2]).norm();
            (k - 1.0) * s[0].min(s[1]).min(s[2])
        }
        GeomKind::Plane => q.z,
        GeomKind::Box | GeomKind::Mesh => {
            let d = q.abs() - Vector3::from(*s);
            d.max().min(0.0) + d.sup(&Vector3::zeros()).norm()
        }
        GeomKind::Other => f64::INFINITY,
    }
}

fn shape_of(g: &GeomInfo) -> Option<Shape> {
    let size = match (g.kind, &g.mesh) {
        (GeomKind::Other, _) => return None,
        (GeomKind::Mesh, Some((v, _))) => {
            // Half extents of the vertices' box about the geom origin (MuJoCo centres meshes).
            let mut h = [0f64; 3];
            for p in v {
                for k in 0..3 {
                    h[k] = h[k].max(f64::from(p[k]).abs());
                }
            }
            h
        }
        (GeomKind::Mesh, None) => return None,
        _ => g.size,
    };
    Some(Shape {
        geom: g.id,
        kind: g.kind,
        size,
    })
}

impl TactileSensor {
    /// Maps for `modules` of `scene` (each must have a plate).
    pub fn new(scene: &Scene, modules: &[&str]) -> Result<Self, crate::SimError> {
        let geoms = scene.model.geoms();
        let mut out = Vec::new();
        for m in modules {
            let pi = scene
                .plates
                .iter()
                .position(|p| p.module == *m)
                .ok_or_else(|| crate::SimError::Name {
                    kind: "module",
                    name: (*m).to_owned(),
                })?;
            let p = &scene.plates[pi];
            let shapes = geoms
                .iter()
                .filter(|g| g.collides && g.body != p.plate_body() && g.body != p.holder_body())
                .filter_map(shape_of)
                .collect();
            out.push(((*m).to_owned(), pi, shapes));
        }
        Ok(Self {
            modules: out,
            inverses: Vec::new(),
        })
    }

    /// The world position of cell (row, col) of plate `plate` in `state`.
    pub fn cell_point(
        scene: &Scene,
        state: &State,
        plate: usize,
        row: usize,
        col: usize,
    ) -> Point3<f64> {
        scene.plates[plate].pose(state) * cell_local(row, col)
    }

    /// The maps of every module in `state`, written into `out` (resized as needed).
    pub fn measure(&mut self, scene: &Scene, state: &State, out: &mut Vec<TactileMap>) {
        out.resize_with(self.modules.len(), || TactileMap {
            module: String::new(),
            cells: Vec::new(),
        });
        for ((module, pi, shapes), map) in self.modules.iter().zip(out.iter_mut()) {
            map.module.clone_from(module);
            map.cells.clear();
            map.cells.resize(ROWS * COLS, 0.0);
            // Poses once per call, not per cell: the plate's, and every shape's inverse.
            let plate = scene.plates[*pi].pose(state);
            self.inverses.clear();
            self.inverses
                .extend(shapes.iter().map(|s| state.geom_pose(s.geom).inverse()));
            for row in 0..ROWS {
                for col in 0..COLS {
                    let p = plate * cell_local(row, col);
                    let mut d = f64::INFINITY;
                    for (s, inv) in shapes.iter().zip(&self.inverses) {
                        let q = (inv * p).coords;
                        d = d.min(sdf(s.kind, &s.size, &q));
                    }
                    map.cells[row * COLS + col] = (RANGE - d).max(0.0) as f32;
                }
            }
        }
    }
}

/// Cell (row, col)'s centre on the contact face, in the plate link frame.
fn cell_local(row: usize, col: usize) -> Point3<f64> {
    let y = FACE_CENTRE.y + FACE_HALF[0] * (2.0 * (col as f64 + 0.5) / COLS as f64 - 1.0);
    let z = FACE_CENTRE.z + FACE_HALF[1] * (2.0 * (row as f64 + 0.5) / ROWS as f64 - 1.0);
    Point3::new(FACE_CENTRE.x, y, z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitive_distances_are_exact_on_the_axes() {
        let q = Vector3::new(0.0, 0.0, 0.3);
        assert!((sdf(GeomKind::Sphere, &[0.1, 0.0, 0.0], &q) - 0.2).abs() < 1e-12);
        assert!((sdf(GeomKind::Box, &[0.1, 0.1, 0.1], &q) - 0.2).abs() < 1e-12);
        // Inside: the nearest face (x = ±0.1) is 0.1 away, nearer than the top (0.2 away).
        assert!((sdf(GeomKind::Box, &[0.1, 0.1, 0.5], &q) + 0.1).abs() < 1e-12);
        assert!((sdf(GeomKind::Cylinder, &[0.1, 0.2, 0.0], &q) - 0.1).abs() < 1e-12);
        assert!((sdf(GeomKind::Capsule, &[0.05, 0.2, 0.0], &q) - 0.05).abs() < 1e-12);
        assert!((sdf(GeomKind::Plane, &[0.0; 3], &q) - 0.3).abs() < 1e-12);
        // Off a box's edge the distance is Euclidean to the edge.
        let e = Vector3::new(0.13, 0.0, 0.14);
        assert!((sdf(GeomKind::Box, &[0.1, 0.1, 0.1], &e) - 0.05).abs() < 1e-12);
    }
}
