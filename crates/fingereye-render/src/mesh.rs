//! Triangle meshes: the primitives a physics scene is made of (box, sphere, cylinder, capsule, plane,
//! ellipsoid) and arbitrary triangle soups (mesh geoms), with outward normals and texture coordinates.

use std::collections::HashMap;
use std::f32::consts::PI;

/// One vertex: position (m, mesh frame), outward unit normal, texture coordinates.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Vertex {
    /// Position in the mesh frame (m).
    pub position: [f32; 3],
    /// Outward unit normal.
    pub normal: [f32; 3],
    /// Texture coordinates (m of surface for primitives, so a texture's scale is physical).
    pub uv: [f32; 2],
}

/// An indexed triangle mesh, counter-clockwise seen from outside.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertices.
    pub vertices: Vec<Vertex>,
    /// Three indices per triangle.
    pub indices: Vec<u32>,
}

/// Segments around a circle of the round primitives.
const SEGMENTS: u32 = 32;
/// Rings from pole to pole of spheres (and per hemisphere of capsules, halved).
const RINGS: u32 = 16;

impl Mesh {
    /// Number of triangles.
    pub fn triangles(&self) -> usize {
        self.indices.len() / 3
    }

    /// Whether the mesh is a closed surface wound outward everywhere: every edge of its
    /// non-degenerate triangles is shared by exactly two of them in opposite directions (vertices
    /// matched by position, so per-face copies count as one) and the enclosed volume is positive.
    /// Such a mesh's back faces are never visible from outside and can be culled.
    pub fn is_closed(&self) -> bool {
        if self.indices.is_empty() || !self.indices.len().is_multiple_of(3) {
            return false;
        }
        // −0.0 + 0.0 = +0.0, so both zeros give one key.
        let key = |i: u32| {
            self.vertices
                .get(i as usize)
                .map(|v| v.position.map(|c| (c + 0.0).to_bits()))
        };
        let mut ids: HashMap<[u32; 3], u32> = HashMap::new();
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        let mut volume = 0.0f64;
        for t in self.indices.chunks_exact(3) {
            let mut tri = [0u32; 3];
            for k in 0..3 {
                let Some(kk) = key(t[k]) else {
                    return false;
                };
                let next = ids.len() as u32;
                tri[k] = *ids.entry(kk).or_insert(next);
            }
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                continue;
            }
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                // +1 for a → b, −1 for b → a: a closed, consistently wound surface sums to 0 with
                // each direction used once.
                let (lo, hi, d) = if a < b { (a, b, 1) } else { (b, a, -1) };
                let e = edges.entry((lo, hi)).or_insert(0);
                if (*e > 0 && d > 0) || (*e < 0 && d < 0) {
                    return false;
                }
                *e += d;
            }
            let [a, b, c] = [0, 1, 2].map(|k| self.vertices[t[k] as usize].position.map(f64::from));
            let cr = [
                b[1] * c[2] - b[2] * c[1],
                b[2] * c[0] - b[0] * c[2],
                b[0] * c[1] - b[1] * c[0],
            ];
            volume += a[0] * cr[0] + a[1] * cr[1] + a[2] * cr[2];
        }
        !edges.is_empty() && edges.values().all(|&e| e == 0) && volume > 0.0
    }

    fn push(&mut self, p: [f32; 3], n: [f32; 3], uv: [f32; 2]) -> u32 {
        self.vertices.push(Vertex {
            position: p,
            normal: n,
            uv,
        });
        (self.vertices.len() - 1) as u32
    }

    /// A box with half sizes `h` (m), centred at the origin.
    pub fn cuboid(h: [f32; 3]) -> Self {
        let mut m = Mesh::default();
        // Each face: normal axis, sign; the two in-plane axes ordered so that (a × b) = outward normal.
        for axis in 0..3 {
            for sign in [1.0f32, -1.0] {
                let (a, b) = match axis {
                    0 => (1, 2),
                    1 => (2, 0),
                    _ => (0, 1),
                };
                let (a, b) = if sign > 0.0 { (a, b) } else { (b, a) };
                let mut n = [0.0; 3];
                n[axis] = sign;
                let base = m.vertices.len() as u32;
                for (sa, sb) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    let mut p = [0.0; 3];
                    p[axis] = sign * h[axis];
                    p[a] = sa * h[a];
                    p[b] = sb * h[b];
                    m.push(p, n, [p[a], p[b]]);
                }
                m.indices
                    .extend_from_slice(&[base, base + 1, base + 2, base, base + 2, base + 3]);
            }
        }
        m
    }

    /// An ellipsoid with semi-axes `r` (m); a sphere when all three are equal.
    pub fn ellipsoid(r: [f32; 3]) -> Self {
        let mut m = Mesh::default();
        for i in 0..=RINGS {
            let theta = PI * i as f32 / RINGS as f32;
            let (st, ct) = polar(i, RINGS);
            for j in 0..=SEGMENTS {
                let phi = 2.0 * PI * j as f32 / SEGMENTS as f32;
                let (sp, cp) = around(j);
                let s = [st * cp, st * sp, ct];
                let p = [r[0] * s[0], r[1] * s[1], r[2] * s[2]];
                let n = normalize([s[0] / r[0], s[1] / r[1], s[2] / r[2]]);
                m.push(p, n, [phi * r[0], theta * r[2]]);
            }
        }
        grid_indices(&mut m, 0, RINGS, SEGMENTS);
        m
    }

    /// A sphere of radius `r` (m).
    pub fn sphere(r: f32) -> Self {
        Self::ellipsoid([r; 3])
    }

    /// A closed cylinder along z: radius `r`, half length `h` (m).
    pub fn cylinder(r: f32, h: f32) -> Self {
        let mut m = Mesh::default();
        let base = m.vertices.len() as u32;
        for k in 0..=1 {
            // Top row first, as `grid_indices` expects.
            let z = if k == 0 { h } else { -h };
            for j in 0..=SEGMENTS {
                let phi = 2.0 * PI * j as f32 / SEGMENTS as f32;
                let (s, c) = around(j);
                m.push([r * c, r * s, z], [c, s, 0.0], [phi * r, z]);
            }
        }
        grid_indices(&mut m, base, 1, SEGMENTS);
        for (z, nz) in [(h, 1.0f32), (-h, -1.0)] {
            let centre = m.push([0.0, 0.0, z], [0.0, 0.0, nz], [0.0, 0.0]);
            let first = m.vertices.len() as u32;
            for j in 0..SEGMENTS {
                let (s, c) = around(j);
                m.push([r * c, r * s, z], [0.0, 0.0, nz], [r * c, r * s]);
            }
            for j in 0..SEGMENTS {
                let (a, b) = (first + j, first + (j + 1) % SEGMENTS);
                if nz > 0.0 {
                    m.indices.extend_from_slice(&[centre, a, b]);
                } else {
                    m.indices.extend_from_slice(&[centre, b, a]);
                }
            }
        }
        m
    }

    /// A capsule along z: radius `r`, half length `h` of the cylindrical part (m).
    pub fn capsule(r: f32, h: f32) -> Self {
        let mut m = Mesh::default();
        let half_rings = RINGS / 2;
        // Rings from the top pole down: the upper hemisphere shifted by +h, the lower by −h; the
        // equator appears twice (once per hemisphere), which makes the cylinder band.
        let mut rows = 0;
        for (shift, range) in [(h, 0..=half_rings), (-h, half_rings..=RINGS)] {
            for i in range {
                let theta = PI * i as f32 / RINGS as f32;
                let (st, ct) = polar(i, RINGS);
                for j in 0..=SEGMENTS {
                    let phi = 2.0 * PI * j as f32 / SEGMENTS as f32;
                    let (sp, cp) = around(j);
                    let n = [st * cp, st * sp, ct];
                    m.push(
                        [r * n[0], r * n[1], r * n[2] + shift],
                        n,
                        [phi * r, r * theta + shift],
                    );
                }
                rows += 1;
            }
        }
        grid_indices(&mut m, 0, rows - 1, SEGMENTS);
        m
    }

    /// A finite plane in z = 0 facing +z with half sizes `hx`, `hy` (m).
    pub fn plane(hx: f32, hy: f32) -> Self {
        let mut m = Mesh::default();
        for (x, y) in [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)] {
            m.push([x, y, 0.0], [0.0, 0.0, 1.0], [x, y]);
        }
        m.indices.extend_from_slice(&[0, 1, 2, 0, 2, 3]);
        m
    }

    /// A mesh from triangle soup: positions and counter-clockwise faces; flat normals per face
    /// (vertices are split per face so edges stay sharp), planar texture coordinates.
    pub fn from_triangles(positions: &[[f32; 3]], faces: &[[u32; 3]]) -> Self {
        let mut m = Mesh::default();
        for f in faces {
            let p = f.map(|i| positions.get(i as usize).copied().unwrap_or([0.0; 3]));
            let e1 = sub(p[1], p[0]);
            let e2 = sub(p[2], p[0]);
            let n = normalize(cross(e1, e2));
            for q in p {
                let idx = m.push(q, n, [q[0] + q[2], q[1] + q[2]]);
                m.indices.push(idx);
            }
        }
        m
    }
}

/// (sin, cos) of the j-th of `SEGMENTS` steps around a circle, the last equal to the first to the bit
/// so that seams close exactly.
fn around(j: u32) -> (f32, f32) {
    let phi = 2.0 * PI * (j % SEGMENTS) as f32 / SEGMENTS as f32;
    phi.sin_cos()
}

/// (sin, cos) of the polar angle of ring `i` of `rings`, exact at the poles (so pole vertices coincide).
fn polar(i: u32, rings: u32) -> (f32, f32) {
    match i {
        0 => (0.0, 1.0),
        _ if i == rings => (0.0, -1.0),
        _ => (PI * i as f32 / rings as f32).sin_cos(),
    }
}

/// Indices of a (rows + 1) × (segments + 1) vertex grid starting at `base`, row-major, wound so a
/// grid whose rows run from +z to −z and columns counter-clockwise about z faces outward.
fn grid_indices(m: &mut Mesh, base: u32, rows: u32, segments: u32) {
    let stride = segments + 1;
    for i in 0..rows {
        for j in 0..segments {
            let a = base + i * stride + j;
            let b = a + stride;
            m.indices.extend_from_slice(&[a, b, a + 1, a + 1, b, b + 1]);
        }
    }
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n > 0.0 {
        [v[0] / n, v[1] / n, v[2] / n]
    } else {
        [0.0, 0.0, 1.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Signed volume by the divergence theorem: positive iff the winding is outward everywhere.
    fn volume(m: &Mesh) -> f32 {
        m.indices
            .chunks_exact(3)
            .map(|t| {
                let [a, b, c] = [0, 1, 2].map(|k| m.vertices[t[k] as usize].position);
                let cr = cross(b, c);
                (a[0] * cr[0] + a[1] * cr[1] + a[2] * cr[2]) / 6.0
            })
            .sum()
    }

    #[test]
    fn primitives_are_closed_outward_and_of_the_right_volume() {
        let rel = |got: f32, want: f32| ((got - want) / want).abs();
        assert!(rel(volume(&Mesh::cuboid([0.1, 0.2, 0.3])), 8.0 * 0.006) < 1e-5);
        let v_sphere = 4.0 / 3.0 * PI * 0.05f32.powi(3);
        assert!(rel(volume(&Mesh::sphere(0.05)), v_sphere) < 0.03);
        let v_cyl = PI * 0.02f32.powi(2) * 0.1;
        assert!(rel(volume(&Mesh::cylinder(0.02, 0.05)), v_cyl) < 0.02);
        let v_cap = v_cyl + 4.0 / 3.0 * PI * 0.02f32.powi(3);
        assert!(rel(volume(&Mesh::capsule(0.02, 0.05)), v_cap) < 0.03);
        let soup = Mesh::from_triangles(
            &[
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            &[[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        );
        assert!(rel(volume(&soup), 1.0 / 6.0) < 1e-5);
    }

    #[test]
    fn primitives_and_closed_soups_are_closed_open_or_inward_ones_are_not() {
        for m in [
            Mesh::cuboid([0.1, 0.2, 0.3]),
            Mesh::sphere(0.05),
            Mesh::ellipsoid([0.05, 0.02, 0.03]),
            Mesh::cylinder(0.02, 0.05),
            Mesh::capsule(0.02, 0.05),
        ] {
            assert!(m.is_closed(), "{} triangles", m.triangles());
        }
        let tetra = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        let faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        assert!(Mesh::from_triangles(&tetra, &faces).is_closed());
        // Wound inward: closed but negative volume.
        let inward = faces.map(|[a, b, c]| [a, c, b]);
        assert!(!Mesh::from_triangles(&tetra, &inward).is_closed());
        // One face flipped: an edge used twice in the same direction.
        let mixed = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 3, 2]];
        assert!(!Mesh::from_triangles(&tetra, &mixed).is_closed());
        // One face missing: a boundary.
        assert!(!Mesh::from_triangles(&tetra, &faces[..3]).is_closed());
        assert!(!Mesh::plane(0.1, 0.1).is_closed());
        assert!(!Mesh::default().is_closed());
    }

    #[test]
    fn normals_point_away_from_the_centre() {
        for m in [
            Mesh::cuboid([0.1, 0.2, 0.3]),
            Mesh::sphere(0.1),
            Mesh::cylinder(0.1, 0.2),
            Mesh::capsule(0.1, 0.2),
        ] {
            for v in &m.vertices {
                let d = v.position[0] * v.normal[0]
                    + v.position[1] * v.normal[1]
                    + v.position[2] * v.normal[2];
                assert!(d > 0.0, "{v:?}");
            }
        }
    }
}
