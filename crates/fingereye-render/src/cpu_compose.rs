//! The compose step of views without sub-rays done on the host: each output pixel is a bilinear tap
//! of the world atlas at its lens-table ray, times the view's tint. On a CPU adapter (lavapipe) a
//! fragment costs tens of nanoseconds while this loop costs a few, so the renderer reads back the
//! world atlas and composes these views here; on a GPU the compose pass does the same work.

use rayon::prelude::*;

use crate::lens::LensTable;

/// One output pixel's bilinear tap: byte offset of its top-left world texel in the mapped world
/// atlas, and the weights of the right and lower neighbours (1/256, the sub-texel precision of a
/// GPU's bilinear filter).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Tap {
    offset: u32,
    wx: u32,
    wy: u32,
}

/// A pixel without a ray (beyond the lens model's valid radius): black.
const NO_RAY: u32 = u32::MAX;

/// A run of one view's pixels on one row of the output atlas.
#[derive(Clone, Copy, Debug)]
struct Span {
    /// First pixel's column in the atlas.
    x: u32,
    /// Pixels in the run.
    len: u32,
    /// Index of the run's first tap.
    first_tap: u32,
    /// For an undistorted pinhole: byte offset in the world atlas of the row it copies (no taps).
    copy_from: Option<u32>,
    /// View it belongs to (for its tint).
    view: u32,
}

/// Where one view sits: in the output atlas, in the world atlas, and its world-pass pinhole.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ComposedView<'a> {
    /// Index of the view (tints are per view).
    pub view: u32,
    /// Its lens table.
    pub table: &'a LensTable,
    /// Its output region's origin in the output atlas (px).
    pub out_origin: [u32; 2],
    /// Where its output sits in its world region when the world pass is its output pixel for pixel.
    pub copy_offset: Option<[u32; 2]>,
    /// Its world region's origin in the world atlas (px).
    pub world_origin: [u32; 2],
}

/// The precomputed taps of every host-composed view, grouped by output-atlas row.
#[derive(Clone, Debug)]
pub(crate) struct CpuCompose {
    taps: Vec<Tap>,
    /// Per output-atlas row: the runs on it.
    rows: Vec<Vec<Span>>,
    /// Byte pitch of the mapped world atlas the offsets refer to.
    world_pitch: u32,
}

impl CpuCompose {
    /// Taps for `views` over a world atlas of `world_size` texels whose rows are `world_pitch` bytes
    /// apart, into an output atlas `out_height` rows high.
    pub fn new(
        views: &[ComposedView<'_>],
        world_size: [u32; 2],
        world_pitch: u32,
        out_height: u32,
    ) -> Self {
        let mut taps = Vec::new();
        let mut rows = vec![Vec::new(); out_height as usize];
        let (max_x, max_y) = (
            f64::from(world_size[0].saturating_sub(2)),
            f64::from(world_size[1].saturating_sub(2)),
        );
        for v in views {
            let t = v.table;
            let k = t.world_k;
            for y in 0..t.height {
                let row = (v.out_origin[1] + y) as usize;
                let Some(spans) = rows.get_mut(row) else {
                    continue;
                };
                let copy_from = v.copy_offset.map(|o| {
                    (v.world_origin[1] + o[1] + y) * world_pitch + (v.world_origin[0] + o[0]) * 4
                });
                spans.push(Span {
                    x: v.out_origin[0],
                    len: t.width,
                    first_tap: taps.len() as u32,
                    copy_from,
                    view: v.view,
                });
                if copy_from.is_some() {
                    continue;
                }
                for x in 0..t.width {
                    let r = &t.rays[((y * t.width + x) * 4) as usize..][..4];
                    if r[2] < 0.5 {
                        taps.push(Tap {
                            offset: NO_RAY,
                            wx: 0,
                            wy: 0,
                        });
                        continue;
                    }
                    // World texel coordinates with centres at integers, as the compose shader
                    // samples them (from the same f32 ray).
                    let qx = f64::from(v.world_origin[0]) + k[0] * f64::from(r[0]) + k[2];
                    let qy = f64::from(v.world_origin[1]) + k[1] * f64::from(r[1]) + k[3];
                    let (x0, y0) = (qx.floor().clamp(0.0, max_x), qy.floor().clamp(0.0, max_y));
                    let w = |f: f64| ((f.clamp(0.0, 1.0) * 256.0).round() as u32).min(256);
                    taps.push(Tap {
                        offset: y0 as u32 * world_pitch + x0 as u32 * 4,
                        wx: w(qx - x0),
                        wy: w(qy - y0),
                    });
                }
            }
        }
        Self {
            taps,
            rows,
            world_pitch,
        }
    }

    /// Whether there is nothing to compose.
    pub fn is_empty(&self) -> bool {
        self.taps.is_empty()
    }

    /// Composes into `atlas` (RGBA8 rows of `row_bytes`) from the mapped world atlas `world`, each
    /// view's colour times `tints[view]`.
    pub fn run(&self, world: &[u8], tints: &[[f32; 3]], atlas: &mut [u8], row_bytes: usize) {
        let pitch = self.world_pitch as usize;
        atlas
            .par_chunks_mut(row_bytes)
            .zip(self.rows.par_iter())
            .for_each(|(row, spans)| {
                for s in spans {
                    let tint = tints.get(s.view as usize).map_or([256; 3], |t| {
                        t.map(|c| (c.clamp(0.0, 1.0) * 256.0).round() as u32)
                    });
                    let Some(out) = row.get_mut(s.x as usize * 4..(s.x + s.len) as usize * 4)
                    else {
                        continue;
                    };
                    // Pinholes have no plate, so no tint: their rows are copies.
                    if let Some(from) = s.copy_from {
                        match world.get(from as usize..from as usize + out.len()) {
                            Some(src) => out.copy_from_slice(src),
                            None => out.fill(0),
                        }
                        continue;
                    }
                    let taps = &self.taps[s.first_tap as usize..][..s.len as usize];
                    for (px, tap) in out.chunks_exact_mut(4).zip(taps) {
                        px.copy_from_slice(&bilinear(world, pitch, *tap, tint));
                    }
                }
            });
    }
}

/// One tap's RGBA8 colour (alpha 255), tinted (1/256); black for a pixel without a ray or one whose
/// texels fall outside `world`. Two channels per 32-bit lane (0x00BB00RR, 0x00AA00GG), so each
/// lerp is two multiplies for all four channels.
#[inline]
fn bilinear(world: &[u8], pitch: usize, tap: Tap, tint: [u32; 3]) -> [u8; 4] {
    const LANES: u32 = 0x00FF_00FF;
    if tap.offset == NO_RAY {
        return [0, 0, 0, 255];
    }
    let o = tap.offset as usize;
    let texel = |at: usize| {
        world
            .get(at..at + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    let (Some(a), Some(b), Some(c), Some(d)) = (
        texel(o),
        texel(o + 4),
        texel(o + pitch),
        texel(o + pitch + 4),
    ) else {
        return [0, 0, 0, 255];
    };
    // Rounded: at most 255 × 256 + 128 per 16-bit lane, so lanes never carry into each other.
    const HALF: u32 = 0x0080_0080;
    let lerp = |p: u32, q: u32, w: u32| {
        let lo = ((p & LANES) * (256 - w) + (q & LANES) * w + HALF) >> 8;
        let hi = (((p >> 8) & LANES) * (256 - w) + ((q >> 8) & LANES) * w + HALF) >> 8;
        (lo & LANES) | ((hi & LANES) << 8)
    };
    let v = lerp(lerp(a, b, tap.wx), lerp(c, d, tap.wx), tap.wy);
    let ch = |k: u32| (((v >> (8 * k)) & 0xFF) * tint[k as usize] + 128) >> 8;
    [ch(0) as u8, ch(1) as u8, ch(2) as u8, 255]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taps_at_texel_centres_copy_and_between_them_interpolate() {
        // 2×2 world texels: 0, 100 on the top row; 200, 40 below.
        let pitch = 8;
        let world = [
            0u8, 0, 0, 255, 100, 100, 100, 255, 200, 200, 200, 255, 40, 40, 40, 255,
        ];
        let one = [256; 3];
        let at = |wx: u32, wy: u32| bilinear(&world, pitch, Tap { offset: 0, wx, wy }, one)[0];
        assert_eq!(at(0, 0), 0);
        assert_eq!(at(256, 0), 100);
        assert_eq!(at(0, 256), 200);
        assert_eq!(at(256, 256), 40);
        // Centre: the mean of the four (85), to within the 8-bit weights' truncation.
        assert!((84..=85).contains(&at(128, 128)));
        // A quarter of the way right on the top row: 25.
        assert_eq!(at(64, 0), 25);
        // Half tint halves.
        let half = bilinear(
            &world,
            pitch,
            Tap {
                offset: 0,
                wx: 256,
                wy: 0,
            },
            [128; 3],
        );
        assert_eq!(half, [50, 50, 50, 255]);
        // No ray, or a tap past the end of the atlas: black, never a panic.
        assert_eq!(
            bilinear(
                &world,
                pitch,
                Tap {
                    offset: NO_RAY,
                    wx: 0,
                    wy: 0
                },
                one
            ),
            [0, 0, 0, 255]
        );
        assert_eq!(
            bilinear(
                &world,
                pitch,
                Tap {
                    offset: 12,
                    wx: 0,
                    wy: 0
                },
                one
            ),
            [0, 0, 0, 255]
        );
    }
}
