//! What the tracker knows about a board before any frame: where each tag's edge samples sit, how wide
//! the white band outside each one is, and which data cells beside the border are white.

use fingereye_tags::{BoardLayout, TagError, TagFamily};
use nalgebra::{Point3, Vector2};

use super::TrackerConfig;
use crate::error::SenseError;

/// Most white stretches beside one sample.
pub(super) const MAX_INTERVALS: usize = 4;

/// What the tracker knows in advance about one edge sample, in tag-local units.
#[derive(Clone, Copy, Debug)]
pub(super) struct SamplePlan {
    /// The sample on the black square's edge, tag-local (m).
    pub(super) local: Vector2<f64>,
    /// Outward normal in tag-local coordinates.
    pub(super) outward: Vector2<f64>,
    /// Width of the white band outside, m.
    pub(super) white: f64,
    /// Whether the band ends at another tag's black square.
    pub(super) next_black: bool,
    /// White data stretches beside the border along the edge, relative to the sample, m.
    pub(super) intervals: [(f64, f64); MAX_INTERVALS],
    /// How many of `intervals` are used.
    pub(super) n_intervals: usize,
}

/// One layout tag as the tracker needs it.
#[derive(Clone, Debug)]
pub(super) struct TagPlan {
    pub(super) id: u32,
    /// Plate-frame corners (m), TL, TR, BR, BL.
    pub(super) corners: [Point3<f64>; 4],
    /// Half the black square's edge (m): its tag-local corners are (±h, ±h), TL, TR, BR, BL.
    pub(super) half_size: f64,
    /// Samples per side.
    pub(super) sides: [Vec<SamplePlan>; 4],
}

/// Plans every layout tag's edge samples (see the module doc).
pub(super) fn build_plan(
    layout: &BoardLayout,
    family: &TagFamily,
    cfg: &TrackerConfig,
) -> Result<Vec<TagPlan>, SenseError> {
    let h = layout.tag_size / 2.0;
    let cell = layout.tag_size / family.width_at_border as f64;
    let quiet = cfg.quiet_zone_mm * 1e-3;
    let local_corners = [
        Vector2::new(-h, -h),
        Vector2::new(h, -h),
        Vector2::new(h, h),
        Vector2::new(-h, h),
    ];
    let mut plan = Vec::with_capacity(layout.tags.len());
    for t in &layout.tags {
        let bitmap = family.bitmap(t.id).ok_or_else(|| TagError::Invalid {
            field: format!("tags[id={}]", t.id),
            value: t.id.to_string(),
            rule: "id is not in the family",
        })?;
        let corners = layout.corners(t).map(|p| Point3::new(p.x, p.y, 0.0));
        let mut sides: [Vec<SamplePlan>; 4] = Default::default();
        for (s, side) in sides.iter_mut().enumerate() {
            let (a, b) = (local_corners[s], local_corners[(s + 1) % 4]);
            let along = (b - a).normalize();
            let outward = Vector2::new(along.y, -along.x);
            for k in 0..cfg.samples_per_edge {
                let f = 0.04 + 0.92 * (k as f64 + 0.5) / cfg.samples_per_edge as f64;
                let local = a + (b - a) * f;
                let (white, next_black) = white_band(
                    layout,
                    t.id,
                    layout.local_to_plate(t, local),
                    rotate(t.theta, outward),
                    quiet,
                );
                // White data cells beside the border: sample the bitmap one and a half cells inside.
                let mut intervals = [(0.0, 0.0); MAX_INTERVALS];
                let mut n = 0usize;
                let probe_depth = 1.5 * cell;
                let mut run_start: Option<f64> = None;
                let steps = 56;
                for j in 0..=steps {
                    let u = -2.0 * cell + 4.0 * cell * j as f64 / steps as f64;
                    let p = local - outward * probe_depth + along * u;
                    let white_here = j < steps && cell_white(&bitmap, family, layout.tag_size, p);
                    match (white_here, run_start) {
                        (true, None) => run_start = Some(u),
                        (false, Some(u0)) => {
                            if n < MAX_INTERVALS {
                                intervals[n] = (u0, u);
                                n += 1;
                            }
                            run_start = None;
                        }
                        _ => {}
                    }
                }
                side.push(SamplePlan {
                    local,
                    outward,
                    white,
                    next_black,
                    intervals,
                    n_intervals: n,
                });
            }
        }
        plan.push(TagPlan {
            id: t.id,
            corners,
            half_size: h,
            sides,
        });
    }
    Ok(plan)
}

fn rotate(theta: f64, v: Vector2<f64>) -> Vector2<f64> {
    let (s, c) = theta.sin_cos();
    Vector2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// Whether the tag-local point `p` (m) falls in a white cell of the bitmap.
fn cell_white(bitmap: &[Vec<bool>], family: &TagFamily, tag_size: f64, p: Vector2<f64>) -> bool {
    let cell = tag_size / family.width_at_border as f64;
    let half_total = family.total_width as f64 / 2.0;
    let col = (p.x / cell + half_total).floor();
    let row = (p.y / cell + half_total).floor();
    if col < 0.0 || row < 0.0 {
        return false;
    }
    let (r, c) = (row as usize, col as usize);
    bitmap
        .get(r)
        .and_then(|line| line.get(c))
        .copied()
        .unwrap_or(false)
}

/// Width of the white band outward from the plate point `p` on tag `id`'s black edge along the plate
/// direction `dir`, and whether it ends at another tag's black square.
fn white_band(
    layout: &BoardLayout,
    id: u32,
    p: Vector2<f64>,
    dir: Vector2<f64>,
    quiet: f64,
) -> (f64, bool) {
    let h = layout.tag_size / 2.0;
    let step = quiet / 50.0;
    let reach = 20.0 * quiet;
    // Only tags near the ray matter; their frames are precomputed once.
    let near: Vec<(u32, Vector2<f64>, f64, f64)> = layout
        .tags
        .iter()
        .filter(|t| (Vector2::new(t.x, t.y) - p).norm() < reach + 2.0 * (h + quiet))
        .map(|t| {
            let (s, c) = t.theta.sin_cos();
            (t.id, Vector2::new(t.x, t.y), c, s)
        })
        .collect();
    let inside = |q: Vector2<f64>, half: f64| -> Option<u32> {
        near.iter().find_map(|&(tid, centre, c, s)| {
            let d = q - centre;
            let (lx, ly) = (c * d.x + s * d.y, -s * d.x + c * d.y);
            (lx.abs() <= half && ly.abs() <= half).then_some(tid)
        })
    };
    let mut s = step;
    while s < reach {
        let q = p + dir * s;
        if near.iter().any(|&(tid, centre, c, sn)| {
            let d = q - centre;
            let (lx, ly) = (c * d.x + sn * d.y, -sn * d.x + c * d.y);
            tid != id && lx.abs() <= h && ly.abs() <= h
        }) {
            return (s, true);
        }
        if inside(q, h + quiet).is_none() {
            return (s, false);
        }
        s += step;
    }
    (quiet, false)
}
