//! The printed tag array as a texture: reflectance and opacity of the print over the plate plane,
//! box-filtered per texel so that bilinear sampling puts every edge where the layout says it is.

use fingereye_tags::{BoardLayout, TagFamily};

use crate::RenderError;

/// Print reflectances and the white band around each tag.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PrintStyle {
    /// Reflectance of black cells in [0, 1].
    pub black: f32,
    /// Reflectance of white cells and the quiet band in [0, 1].
    pub white: f32,
    /// Width of the white band around each tag's black square (m).
    pub quiet_zone: f64,
}

impl Default for PrintStyle {
    fn default() -> Self {
        // The same print as the CPU tag-plate renderer's defaults.
        Self {
            black: 0.08,
            white: 0.92,
            quiet_zone: 0.2e-3,
        }
    }
}

/// The tag array of one plate as an RG8 texture over a rectangle of the plate plane.
#[derive(Clone, Debug, PartialEq)]
pub struct PlateArt {
    /// Texels per row.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Two bytes per texel: reflectance × coverage, coverage of the print; row-major from `origin`.
    pub texels: Vec<u8>,
    /// Plate-plane position (m) of the texture's (0, 0) corner.
    pub origin: [f64; 2],
    /// Side of one texel (m).
    pub texel: f64,
}

/// Sub-samples per texel axis when box-filtering the print.
const SUB: usize = 4;

impl PlateArt {
    /// Rasterises `layout`'s tags of `family` at `texel` metres per texel.
    pub fn new(
        layout: &BoardLayout,
        family: &TagFamily,
        style: &PrintStyle,
        texel: f64,
    ) -> Result<Self, RenderError> {
        layout
            .validate(family)
            .map_err(|e| RenderError::InvalidPart {
                what: "plate layout".into(),
                source: Box::new(e),
            })?;
        if !(texel > 0.0 && texel.is_finite()) {
            return Err(RenderError::Input(format!(
                "plate texel {texel} m; must be positive"
            )));
        }
        let half = layout.tag_size / 2.0;
        let outer = half + style.quiet_zone;
        let r = outer * std::f64::consts::SQRT_2;
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for t in &layout.tags {
            lo = [lo[0].min(t.x - r), lo[1].min(t.y - r)];
            hi = [hi[0].max(t.x + r), hi[1].max(t.y + r)];
        }
        if layout.tags.is_empty() {
            return Err(RenderError::Input("plate layout has no tags".into()));
        }
        // One empty texel of margin all round, so the texture's edge is transparent.
        let origin = [lo[0] - texel, lo[1] - texel];
        let width = ((hi[0] - lo[0]) / texel).ceil() as u64 + 2;
        let height = ((hi[1] - lo[1]) / texel).ceil() as u64 + 2;
        if width > 8192 || height > 8192 {
            return Err(RenderError::Input(format!(
                "plate texture {width} × {height} texels exceeds 8192; use a coarser texel than {texel} m"
            )));
        }
        let (width, height) = (width as u32, height as u32);
        let mut refl = vec![0f32; (width * height) as usize];
        let mut cover = vec![0f32; (width * height) as usize];
        let n = family.total_width;
        let border_start = (family.total_width - family.width_at_border) / 2;
        let inv_cell = family.width_at_border as f64 / layout.tag_size;
        let last = family.width_at_border - 1;
        let w_sub = 1.0 / (SUB * SUB) as f32;
        for t in &layout.tags {
            let bitmap = family.bitmap(t.id).unwrap_or_default();
            let white_at = |row: usize, col: usize| {
                bitmap
                    .get(row)
                    .and_then(|r| r.get(col))
                    .copied()
                    .unwrap_or(false)
            };
            let (sin, cos) = t.theta.sin_cos();
            let i0 = (((t.x - r - origin[0]) / texel).floor().max(0.0)) as u32;
            let i1 = ((((t.x + r - origin[0]) / texel).ceil()) as u32).min(width - 1);
            let j0 = (((t.y - r - origin[1]) / texel).floor().max(0.0)) as u32;
            let j1 = ((((t.y + r - origin[1]) / texel).ceil()) as u32).min(height - 1);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    let (mut rs, mut cs) = (0f32, 0f32);
                    for sj in 0..SUB {
                        for si in 0..SUB {
                            let px =
                                origin[0] + texel * (i as f64 + (si as f64 + 0.5) / SUB as f64);
                            let py =
                                origin[1] + texel * (j as f64 + (sj as f64 + 0.5) / SUB as f64);
                            let (dx, dy) = (px - t.x, py - t.y);
                            // Plate → tag-local is R(−θ), as in the layout's corner convention.
                            let lx = cos * dx + sin * dy;
                            let ly = -sin * dx + cos * dy;
                            if lx.abs() < half && ly.abs() < half {
                                let col =
                                    (((lx + half) * inv_cell) as usize).min(last) + border_start;
                                let row =
                                    (((ly + half) * inv_cell) as usize).min(last) + border_start;
                                debug_assert!(row < n && col < n);
                                rs += if white_at(row, col) {
                                    style.white
                                } else {
                                    style.black
                                };
                                cs += 1.0;
                            } else if lx.abs() < outer && ly.abs() < outer {
                                rs += style.white;
                                cs += 1.0;
                            }
                        }
                    }
                    if cs > 0.0 {
                        let k = (j * width + i) as usize;
                        // Tags do not overlap in a valid layout, so sums from two tags never mix.
                        refl[k] += rs * w_sub;
                        cover[k] += cs * w_sub;
                    }
                }
            }
        }
        let mut texels = Vec::with_capacity(refl.len() * 2);
        for (r, c) in refl.iter().zip(&cover) {
            // Premultiplied by coverage, so bilinear filtering across a print edge stays correct.
            let c = c.min(1.0);
            texels.push((r.min(1.0) * 255.0).round() as u8);
            texels.push((c * 255.0).round() as u8);
        }
        Ok(Self {
            width,
            height,
            texels,
            origin,
            texel,
        })
    }

    /// The texels padded with transparent texels to `w × h` (at least the art's size), followed by
    /// its mip chain down to 1 × 1, each level the 2 × 2 box average of the one above (the data is
    /// premultiplied, so averaging is exact area filtering). Returns (width, height, texels) per level.
    pub fn mip_chain(&self, w: u32, h: u32) -> Vec<(u32, u32, Vec<u8>)> {
        let (w, h) = (w.max(self.width), h.max(self.height));
        let mut base = vec![0u8; (w * h * 2) as usize];
        for y in 0..self.height as usize {
            let src = &self.texels[y * self.width as usize * 2..(y + 1) * self.width as usize * 2];
            base[y * w as usize * 2..y * w as usize * 2 + src.len()].copy_from_slice(src);
        }
        let mut levels = vec![(w, h, base)];
        while let Some((pw, ph, prev)) = levels.last() {
            if *pw == 1 && *ph == 1 {
                break;
            }
            let (nw, nh) = ((pw / 2).max(1), (ph / 2).max(1));
            let mut next = vec![0u8; (nw * nh * 2) as usize];
            for y in 0..nh {
                for x in 0..nw {
                    for c in 0..2 {
                        let mut acc = 0u32;
                        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                            let sx = (2 * x + dx).min(pw - 1);
                            let sy = (2 * y + dy).min(ph - 1);
                            acc += u32::from(prev[((sy * pw + sx) * 2 + c) as usize]);
                        }
                        next[((y * nw + x) * 2 + c) as usize] = ((acc + 2) / 4) as u8;
                    }
                }
            }
            levels.push((nw, nh, next));
        }
        levels
    }

    /// Plate-plane extent of the texture (m).
    pub fn extent(&self) -> [f64; 2] {
        [
            self.width as f64 * self.texel,
            self.height as f64 * self.texel,
        ]
    }
}
