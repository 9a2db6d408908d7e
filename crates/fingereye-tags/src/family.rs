//! Tag families: code tables, bit layouts, bitmaps and decoding in all four rotations.
//!
//! A family is described exactly as the AprilTag reference library describes it: `nbits` data bits, bit
//! `i` sitting at cell (`bit_x[i]`, `bit_y[i]`) counted from the top-left corner of the black border
//! (`width_at_border` cells wide), inside a `total_width`-cell bitmap whose outer ring is the white quiet
//! cell. Bit 0 is the most significant of the `nbits`-bit code. Other families (36h11, 16h5, ...) are
//! loaded from the same JSON format with [`TagFamily::from_json_str`].

use serde_json::Value;

use crate::error::TagError;

/// A tag family: its code table and where each code bit sits in the tag bitmap.
#[derive(Clone, Debug, PartialEq)]
pub struct TagFamily {
    /// Family name, e.g. "tag25h9".
    pub name: String,
    /// Number of data bits per code (at most 64).
    pub nbits: usize,
    /// Minimum Hamming distance between any two codes in any rotation (the `h` of the name).
    pub min_hamming: u32,
    /// Width of the tag in cells measured at the outside of the black border.
    pub width_at_border: usize,
    /// Width of the whole bitmap in cells, including the white quiet ring.
    pub total_width: usize,
    /// True for families whose border ring is white inside a black surround (AprilTag 3's newer
    /// families); kept so such tables load and draw, though the renderer assumes a black square.
    pub reversed_border: bool,
    /// Column of each bit, counted from the outside of the border.
    pub bit_x: Vec<u8>,
    /// Row of each bit, counted from the outside of the border.
    pub bit_y: Vec<u8>,
    /// The code of each id.
    pub codes: Vec<u64>,
}

/// The result of decoding a code read from an image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decoded {
    /// The tag id.
    pub id: u32,
    /// How many clockwise quarter turns of the tag's bitmap the read code shows (0 to 3).
    pub rotation: u8,
    /// How many bits had to be corrected.
    pub hamming: u32,
}

// The tag25h9 code table and bit layout are taken from the AprilTag reference library
// (https://github.com/AprilRobotics/apriltag, tag25h9.c; Copyright (C) 2013-2016, The Regents of The
// University of Michigan; BSD 2-clause licence), as exported to ../shared/data/tags/tag25h9.json.
const TAG25H9_CODES: [u64; 35] = [
    0x156f1f4, 0x1f28cd5, 0x16ce32c, 0x1ea379c, 0x1390f89, //
    0x034fad0, 0x07dcdb5, 0x119ba95, 0x1ae9daa, 0x0df02aa, //
    0x082fc15, 0x0465123, 0x0ceee98, 0x1f17260, 0x14429cd, //
    0x17248a8, 0x16ad452, 0x09670ad, 0x16f65b2, 0x0b8322b, //
    0x05d715b, 0x1a1c7e7, 0x0d7890d, 0x1813522, 0x1c9c611, //
    0x099e4a4, 0x0855234, 0x17b81c0, 0x0c294bb, 0x089fae3, //
    0x044df5f, 0x1360159, 0x0ec31e8, 0x1bcc0f6, 0x0a64f8d, //
];
const TAG25H9_BIT_X: [u8; 25] = [
    1, 2, 3, 4, 2, 3, 5, 5, 5, 5, 4, 4, 5, 4, 3, 2, 4, 3, 1, 1, 1, 1, 2, 2, 3,
];
const TAG25H9_BIT_Y: [u8; 25] = [
    1, 1, 1, 1, 2, 2, 1, 2, 3, 4, 2, 3, 5, 5, 5, 5, 4, 4, 5, 4, 3, 2, 4, 3, 3,
];

/// Names accepted by [`TagFamily::by_name`].
const BUILT_IN: &[&str] = &["tag25h9"];

/// Marks "no source bit" in a rotation permutation.
const NO_BIT: u8 = u8::MAX;

impl TagFamily {
    /// The built-in tag25h9 family (35 codes, minimum Hamming distance 9).
    pub fn tag25h9() -> Self {
        Self {
            name: "tag25h9".to_owned(),
            nbits: 25,
            min_hamming: 9,
            width_at_border: 7,
            total_width: 9,
            reversed_border: false,
            bit_x: TAG25H9_BIT_X.to_vec(),
            bit_y: TAG25H9_BIT_Y.to_vec(),
            codes: TAG25H9_CODES.to_vec(),
        }
    }

    /// A built-in family by name ("tag25h9").
    pub fn by_name(name: &str) -> Result<Self, TagError> {
        match name {
            "tag25h9" => Ok(Self::tag25h9()),
            _ => Err(TagError::UnknownFamily {
                name: name.to_owned(),
                known: BUILT_IN.join(", "),
            }),
        }
    }

    /// Parses and validates a family from the AprilTag-derived JSON format of `tag25h9.json`
    /// (`name`, `ncodes`, `nbits`, `h`, `width_at_border`, `total_width`, `reversed_border`, `bit_x`,
    /// `bit_y`, `codes`).
    pub fn from_json_str(s: &str) -> Result<Self, TagError> {
        let doc: Value = serde_json::from_str(s).map_err(|e| TagError::Parse {
            what: "tag family JSON",
            source: Box::new(e),
        })?;
        let obj = doc.as_object().ok_or_else(|| TagError::Invalid {
            field: "(document)".to_owned(),
            value: json_brief(&doc),
            rule: "must be a JSON object",
        })?;
        const KEYS: [&str; 10] = [
            "name",
            "ncodes",
            "nbits",
            "h",
            "width_at_border",
            "total_width",
            "reversed_border",
            "bit_x",
            "bit_y",
            "codes",
        ];
        // Unknown keys are rejected so that a misspelt key is reported instead of silently ignored.
        if let Some((k, v)) = obj.iter().find(|(k, _)| !KEYS.contains(&k.as_str())) {
            return Err(TagError::Invalid {
                field: k.clone(),
                value: json_brief(v),
                rule: "unknown key (expected name, ncodes, nbits, h, width_at_border, total_width, reversed_border, bit_x, bit_y, codes)",
            });
        }
        let get = |key: &'static str| {
            obj.get(key).ok_or_else(|| TagError::Invalid {
                field: key.to_owned(),
                value: "(missing)".to_owned(),
                rule: "is required",
            })
        };
        let name = get("name")?
            .as_str()
            .ok_or_else(|| TagError::Invalid {
                field: "name".to_owned(),
                value: json_brief(&doc["name"]),
                rule: "must be a string",
            })?
            .to_owned();
        let ncodes = json_uint(get("ncodes")?, "ncodes")?;
        let nbits = json_uint(get("nbits")?, "nbits")?;
        let h = json_uint(get("h")?, "h")?;
        let width_at_border = json_uint(get("width_at_border")?, "width_at_border")?;
        let total_width = json_uint(get("total_width")?, "total_width")?;
        let reversed_border =
            get("reversed_border")?
                .as_bool()
                .ok_or_else(|| TagError::Invalid {
                    field: "reversed_border".to_owned(),
                    value: json_brief(&doc["reversed_border"]),
                    rule: "must be true or false",
                })?;
        let bit_x = json_uint_array(get("bit_x")?, "bit_x")?;
        let bit_y = json_uint_array(get("bit_y")?, "bit_y")?;
        let codes = json_uint_array(get("codes")?, "codes")?;

        let small = |v: u64, field: &str, max: u64| {
            if v > max {
                Err(TagError::Invalid {
                    field: field.to_owned(),
                    value: v.to_string(),
                    rule: "is too large",
                })
            } else {
                Ok(v)
            }
        };
        if ncodes != codes.len() as u64 {
            return Err(TagError::Invalid {
                field: "ncodes".to_owned(),
                value: ncodes.to_string(),
                rule: "must equal the length of codes",
            });
        }
        let nbits = small(nbits, "nbits", 64)? as usize;
        let h = small(h, "h", 64)? as u32;
        let width_at_border = small(width_at_border, "width_at_border", 255)? as usize;
        let total_width = small(total_width, "total_width", 255)? as usize;
        let to_u8 = |v: Vec<u64>, field: &str| -> Result<Vec<u8>, TagError> {
            v.iter()
                .enumerate()
                .map(|(i, &c)| {
                    u8::try_from(c).map_err(|_| TagError::Invalid {
                        field: format!("{field}[{i}]"),
                        value: c.to_string(),
                        rule: "must be below width_at_border",
                    })
                })
                .collect()
        };
        let family = Self {
            name,
            nbits,
            min_hamming: h,
            width_at_border,
            total_width,
            reversed_border,
            bit_x: to_u8(bit_x, "bit_x")?,
            bit_y: to_u8(bit_y, "bit_y")?,
            codes,
        };
        family.validate()?;
        Ok(family)
    }

    /// Checks the internal consistency of the family (what [`TagFamily::from_json_str`] enforces).
    pub fn validate(&self) -> Result<(), TagError> {
        let invalid = |field: &str, value: String, rule: &'static str| {
            Err(TagError::Invalid {
                field: field.to_owned(),
                value,
                rule,
            })
        };
        if self.name.trim().is_empty() {
            return invalid("name", format!("{:?}", self.name), "must not be empty");
        }
        if self.nbits == 0 || self.nbits > 64 {
            return invalid("nbits", self.nbits.to_string(), "must be 1 to 64");
        }
        if self.min_hamming == 0 {
            return invalid("h", "0".to_owned(), "must be at least 1");
        }
        if self.width_at_border < 2 {
            return invalid(
                "width_at_border",
                self.width_at_border.to_string(),
                "must be at least 2",
            );
        }
        if self.total_width < self.width_at_border
            || !(self.total_width - self.width_at_border).is_multiple_of(2)
        {
            return invalid(
                "total_width",
                self.total_width.to_string(),
                "must be width_at_border plus an even number of cells",
            );
        }
        if self.bit_x.len() != self.nbits {
            return invalid(
                "bit_x",
                format!("{} entries", self.bit_x.len()),
                "must have nbits entries",
            );
        }
        if self.bit_y.len() != self.nbits {
            return invalid(
                "bit_y",
                format!("{} entries", self.bit_y.len()),
                "must have nbits entries",
            );
        }
        // Data bits of a normal family lie strictly inside the black border ring.
        let (lo, hi) = if self.reversed_border {
            (0, self.width_at_border)
        } else {
            (1, self.width_at_border - 1)
        };
        for (name, coords) in [("bit_x", &self.bit_x), ("bit_y", &self.bit_y)] {
            for (i, &c) in coords.iter().enumerate() {
                let c = usize::from(c);
                if c < lo || c >= hi {
                    return invalid(
                        &format!("{name}[{i}]"),
                        c.to_string(),
                        "must lie inside the black border (1 to width_at_border - 2)",
                    );
                }
            }
        }
        for i in 0..self.nbits {
            for j in 0..i {
                if self.bit_x[i] == self.bit_x[j] && self.bit_y[i] == self.bit_y[j] {
                    return Err(TagError::Duplicate {
                        field: format!("(bit_x, bit_y)[{i}]"),
                        value: format!("({}, {})", self.bit_x[i], self.bit_y[i]),
                        first: format!("(bit_x, bit_y)[{j}]"),
                    });
                }
            }
        }
        // Decoding in four rotations needs the data cells to map onto themselves under a quarter turn.
        let src = self.rotation_source();
        if let Some(i) = src[..self.nbits].iter().position(|&j| j == NO_BIT) {
            return invalid(
                &format!("(bit_x, bit_y)[{i}]"),
                format!("({}, {})", self.bit_x[i], self.bit_y[i]),
                "the data-bit layout must map onto itself under a 90° rotation",
            );
        }
        if self.codes.is_empty() {
            return invalid("codes", "[]".to_owned(), "must hold at least one code");
        }
        if self.codes.len() > u32::MAX as usize {
            return invalid(
                "codes",
                format!("{} entries", self.codes.len()),
                "has too many codes",
            );
        }
        let mask = self.mask();
        for (i, &c) in self.codes.iter().enumerate() {
            if c & !mask != 0 {
                return invalid(
                    &format!("codes[{i}]"),
                    c.to_string(),
                    "must fit in nbits bits",
                );
            }
        }
        let mut sorted: Vec<(u64, usize)> = self.codes.iter().copied().zip(0..).collect();
        sorted.sort_unstable();
        if let Some(w) = sorted.windows(2).find(|w| w[0].0 == w[1].0) {
            let (first, second) = (w[0].1.min(w[1].1), w[0].1.max(w[1].1));
            return Err(TagError::Duplicate {
                field: format!("codes[{second}]"),
                value: w[0].0.to_string(),
                first: format!("codes[{first}]"),
            });
        }
        Ok(())
    }

    /// The cell (row, column) of bit `i` in the `total_width` × `total_width` bitmap grid.
    ///
    /// Panics if `i >= nbits`, like slice indexing.
    pub fn bit_cell(&self, i: usize) -> (usize, usize) {
        let b = self.border_start();
        (
            usize::from(self.bit_y[i]) + b,
            usize::from(self.bit_x[i]) + b,
        )
    }

    /// Reads a code from a bitmap: bit `i` (bit 0 the most significant) is `white(row, col)` at
    /// [`TagFamily::bit_cell`]`(i)`.
    pub fn code_from_bitmap(&self, white: impl Fn(usize, usize) -> bool) -> u64 {
        (0..self.nbits.min(self.bit_x.len()).min(self.bit_y.len())).fold(0u64, |code, i| {
            let (r, c) = self.bit_cell(i);
            (code << 1) | u64::from(white(r, c))
        })
    }

    /// The bitmap of tag `id` as the AprilTag library draws it: `total_width` rows of `total_width`
    /// cells, `[row][col]`, true = white; `None` when the family has no such id.
    pub fn bitmap(&self, id: u32) -> Option<Vec<Vec<bool>>> {
        let code = *self.codes.get(id as usize)?;
        let n = self.total_width;
        let mut im = vec![vec![false; n]; n];
        // As apriltag_to_image: a one-cell white ring just outside the black border (or, for reversed
        // borders, the border itself), everything else black, then the white data bits.
        let ring = self.width_at_border + if self.reversed_border { 0 } else { 2 };
        if ring <= n && ring >= 1 {
            let s = (n - ring) / 2;
            let e = s + ring - 1;
            let on_ring = |i: usize| i == s || i == e;
            let within = |i: usize| (s..=e).contains(&i);
            for (r, row) in im.iter_mut().enumerate() {
                for (c, cell) in row.iter_mut().enumerate() {
                    *cell = (on_ring(r) && within(c)) || (on_ring(c) && within(r));
                }
            }
        }
        for i in 0..self.nbits {
            let (r, c) = self.bit_cell(i);
            if r < n && c < n {
                im[r][c] = code >> (self.nbits - 1 - i) & 1 == 1;
            }
        }
        Some(im)
    }

    /// The code read from the tag of `code` turned a quarter turn clockwise as displayed (x right,
    /// y down): `new[r][c] = old[N − 1 − c][r]`.
    pub fn rotate90(&self, code: u64) -> u64 {
        self.apply_rotation(&self.rotation_source(), code)
    }

    /// Decodes a code read from an image in any of the four rotations.
    ///
    /// Rotation `r` means rotate90^r(codes\[id\]) is the closest code. Returns the closest match when
    /// its Hamming distance is at most `max_hamming`; `None` when nothing is that close or when two
    /// candidates (other ids, or the same id in another rotation) are equally close.
    pub fn decode(&self, code: u64, max_hamming: u32) -> Option<Decoded> {
        let src = self.rotation_source();
        // Turning the query instead of the table gives the same distances (a rotation only permutes
        // bits) and needs no per-family cache: 3 permutations plus 4·ncodes popcounts per call.
        let mut q = [code & self.mask(); 4];
        for k in 1..4 {
            q[k] = self.apply_rotation(&src, q[k - 1]);
        }
        let mut best = (u32::MAX, 0u32, 0u8);
        let mut tie = false;
        for (k, &qk) in q.iter().enumerate() {
            // q_k = rot^k(code) equals codes[id] when code = rot^(4−k)(codes[id]).
            let rotation = ((4 - k) % 4) as u8;
            for (id, &c) in self.codes.iter().enumerate() {
                let d = (qk ^ c).count_ones();
                if d < best.0 {
                    best = (d, id as u32, rotation);
                    tie = false;
                } else if d == best.0 {
                    tie = true;
                }
            }
        }
        (best.0 <= max_hamming && !tie).then_some(Decoded {
            id: best.1,
            rotation: best.2,
            hamming: best.0,
        })
    }

    /// The number of bit errors the family can always correct: (min_hamming − 1) / 2.
    pub fn max_correctable(&self) -> u32 {
        self.min_hamming.saturating_sub(1) / 2
    }

    /// Offset of the border's outside from the bitmap's edge, in cells.
    fn border_start(&self) -> usize {
        self.total_width.saturating_sub(self.width_at_border) / 2
    }

    /// The mask of the `nbits` low bits.
    fn mask(&self) -> u64 {
        if self.nbits >= 64 {
            u64::MAX
        } else {
            (1u64 << self.nbits) - 1
        }
    }

    /// For each bit `i` of a quarter-turned code, the bit `j` of the original code it comes from
    /// ([`NO_BIT`] where the layout has no bit at the source cell).
    fn rotation_source(&self) -> [u8; 64] {
        let n = self
            .nbits
            .min(64)
            .min(self.bit_x.len())
            .min(self.bit_y.len());
        let w = self.width_at_border;
        let mut src = [NO_BIT; 64];
        // A cell → bit lookup keeps this O(nbits) for the usual small tags; larger ones search.
        const SIDE: usize = 16;
        let mut cell_bit = [NO_BIT; SIDE * SIDE];
        let use_table = w <= SIDE;
        if use_table {
            for j in 0..n {
                let (x, y) = (usize::from(self.bit_x[j]), usize::from(self.bit_y[j]));
                if x < SIDE && y < SIDE {
                    cell_bit[y * SIDE + x] = j as u8;
                }
            }
        }
        for (i, s) in src.iter_mut().enumerate().take(n) {
            // new[row y][col x] = old[row w−1−x][col y], in border coordinates.
            let Some(ys) = (w - 1).checked_sub(usize::from(self.bit_x[i])) else {
                continue;
            };
            let xs = usize::from(self.bit_y[i]);
            *s = if use_table {
                if xs < SIDE && ys < SIDE {
                    cell_bit[ys * SIDE + xs]
                } else {
                    NO_BIT
                }
            } else {
                (0..n)
                    .find(|&j| usize::from(self.bit_x[j]) == xs && usize::from(self.bit_y[j]) == ys)
                    .map_or(NO_BIT, |j| j as u8)
            };
        }
        src
    }

    /// Applies a rotation permutation from [`TagFamily::rotation_source`] to a code.
    fn apply_rotation(&self, src: &[u8; 64], code: u64) -> u64 {
        let n = self.nbits.min(64);
        let mut out = 0u64;
        for (i, &j) in src.iter().enumerate().take(n) {
            if j != NO_BIT && code >> (n - 1 - usize::from(j)) & 1 == 1 {
                out |= 1 << (n - 1 - i);
            }
        }
        out
    }
}

/// A short rendering of a JSON value for error messages.
fn json_brief(v: &Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 40 {
        format!("{}…", s.chars().take(40).collect::<String>())
    } else {
        s
    }
}

/// A non-negative JSON integer.
fn json_uint(v: &Value, field: &str) -> Result<u64, TagError> {
    v.as_u64().ok_or_else(|| TagError::Invalid {
        field: field.to_owned(),
        value: json_brief(v),
        rule: "must be a non-negative integer",
    })
}

/// An array of non-negative JSON integers.
fn json_uint_array(v: &Value, field: &str) -> Result<Vec<u64>, TagError> {
    let arr = v.as_array().ok_or_else(|| TagError::Invalid {
        field: field.to_owned(),
        value: json_brief(v),
        rule: "must be an array of non-negative integers",
    })?;
    arr.iter()
        .enumerate()
        .map(|(i, x)| json_uint(x, &format!("{field}[{i}]")))
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on unexpected errors
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn data_file(name: &str) -> Option<String> {
        crate::test_data::shared_file(name).and_then(|p| std::fs::read_to_string(p).ok())
    }

    #[test]
    fn built_in_table_is_valid_and_matches_json() {
        let f = TagFamily::tag25h9();
        f.validate().unwrap();
        assert_eq!(f.codes.len(), 35);
        assert_eq!(f.max_correctable(), 4);
        if let Some(s) = data_file("tag25h9.json") {
            assert_eq!(TagFamily::from_json_str(&s).unwrap(), f);
        }
        assert_eq!(TagFamily::by_name("tag25h9").unwrap(), f);
        let e = TagFamily::by_name("tag36h11").unwrap_err().to_string();
        assert!(e.contains("tag36h11") && e.contains("tag25h9"), "{e}");
    }

    #[test]
    fn bitmaps_match_reference_library() {
        let Some(s) = data_file("tag25h9_bitmaps.json") else {
            return;
        };
        let want: Vec<Vec<String>> = serde_json::from_str(&s).unwrap();
        let f = TagFamily::tag25h9();
        assert_eq!(want.len(), 35);
        for (id, rows) in want.iter().enumerate() {
            let got = f.bitmap(id as u32).unwrap();
            let got: Vec<String> = got
                .iter()
                .map(|r| r.iter().map(|&w| if w { '1' } else { '0' }).collect())
                .collect();
            assert_eq!(&got, rows, "tag {id}");
        }
        assert!(f.bitmap(35).is_none());
    }

    #[test]
    fn code_from_bitmap_inverts_bitmap() {
        let f = TagFamily::tag25h9();
        for (id, &c) in f.codes.iter().enumerate() {
            let bm = f.bitmap(id as u32).unwrap();
            assert_eq!(f.code_from_bitmap(|r, col| bm[r][col]), c);
        }
    }

    #[test]
    fn rotate90_matches_bitmap_rotation_and_has_order_four() {
        let f = TagFamily::tag25h9();
        let n = f.total_width;
        for (id, &c) in f.codes.iter().enumerate() {
            let old = f.bitmap(id as u32).unwrap();
            let rotated = f.code_from_bitmap(|r, col| old[n - 1 - col][r]);
            assert_eq!(f.rotate90(c), rotated, "tag {id}");
            let mut x = c;
            for _ in 0..4 {
                x = f.rotate90(x);
            }
            assert_eq!(x, c);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..1000 {
            let c = rng.random::<u64>() & ((1 << 25) - 1);
            let r4 = (0..4).fold(c, |x, _| f.rotate90(x));
            assert_eq!(r4, c);
        }
    }

    #[test]
    fn every_code_in_every_rotation_decodes_exactly() {
        let f = TagFamily::tag25h9();
        for (id, &c) in f.codes.iter().enumerate() {
            let mut x = c;
            for rotation in 0..4u8 {
                assert_eq!(
                    f.decode(x, 0),
                    Some(Decoded {
                        id: id as u32,
                        rotation,
                        hamming: 0
                    })
                );
                x = f.rotate90(x);
            }
        }
    }

    #[test]
    fn correctable_bit_flips_decode_to_the_right_tag() {
        let f = TagFamily::tag25h9();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for trial in 0..20_000 {
            let id = rng.random_range(0..f.codes.len());
            let rotation = rng.random_range(0..4u8);
            let mut code = (0..rotation).fold(f.codes[id], |x, _| f.rotate90(x));
            let flips = 1 + trial % f.max_correctable() as usize;
            let mut flipped = 0u64;
            while flipped.count_ones() < flips as u32 {
                flipped |= 1 << rng.random_range(0..f.nbits);
            }
            code ^= flipped;
            let d = f.decode(code, f.max_correctable()).unwrap();
            assert_eq!(
                (d.id as usize, d.rotation, d.hamming),
                (id, rotation, flips as u32)
            );
            // With a lower limit the same code must be refused rather than misread.
            if flips > 1 {
                assert_eq!(f.decode(code, flips as u32 - 1), None);
            }
        }
    }

    #[test]
    fn minimum_distance_over_rotations_is_at_least_nine() {
        let f = TagFamily::tag25h9();
        let rots: Vec<[u64; 4]> = f
            .codes
            .iter()
            .map(|&c| {
                let r1 = f.rotate90(c);
                let r2 = f.rotate90(r1);
                [c, r1, r2, f.rotate90(r2)]
            })
            .collect();
        let mut min_other = u32::MAX;
        let mut min_self = u32::MAX;
        for (a, ra) in rots.iter().enumerate() {
            for k in 1..4 {
                min_self = min_self.min((ra[0] ^ ra[k]).count_ones());
            }
            for rb in &rots[a + 1..] {
                for &x in ra {
                    min_other = min_other.min((x ^ rb[0]).count_ones());
                }
            }
        }
        println!("tag25h9: min distance between ids {min_other}, between a code and its own rotations {min_self}");
        assert!(min_other >= 9, "min distance between ids {min_other}");
        assert!(min_self >= 9, "min distance to own rotation {min_self}");
    }

    #[test]
    fn decode_refuses_far_and_ambiguous_codes() {
        let f = TagFamily::tag25h9();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut refused = 0;
        for _ in 0..10_000 {
            let c = rng.random::<u64>() & ((1 << 25) - 1);
            match f.decode(c, f.max_correctable()) {
                Some(d) => {
                    let want = (0..d.rotation).fold(f.codes[d.id as usize], |x, _| f.rotate90(x));
                    assert_eq!((want ^ c).count_ones(), d.hamming);
                    assert!(d.hamming <= 4);
                }
                None => refused += 1,
            }
        }
        // 140 balls of radius 4 cover only ~2% of the 2^25 codes.
        assert!(refused > 9_000, "{refused}");
        // Bits above nbits are ignored.
        assert_eq!(f.decode(f.codes[3] | 1 << 40, 0).map(|d| d.id), Some(3));
    }

    fn json_with(key: &str, value: &str) -> String {
        let s = data_file("tag25h9.json").unwrap_or_else(|| {
            let f = TagFamily::tag25h9();
            format!(
                r#"{{"name":"tag25h9","ncodes":35,"nbits":25,"h":9,"width_at_border":7,"total_width":9,"reversed_border":false,"bit_x":{:?},"bit_y":{:?},"codes":{:?}}}"#,
                f.bit_x, f.bit_y, f.codes
            )
        });
        let mut v: Value = serde_json::from_str(&s).unwrap();
        if value.is_empty() {
            v.as_object_mut().unwrap().remove(key);
        } else {
            v[key] = serde_json::from_str(value).unwrap();
        }
        v.to_string()
    }

    #[test]
    fn from_json_rejects_bad_input_naming_the_field() {
        let bad_x: Vec<u8> = {
            let mut x = TAG25H9_BIT_X.to_vec();
            x[3] = 6;
            x
        };
        let dup_codes: Vec<u64> = {
            let mut c = TAG25H9_CODES.to_vec();
            c[20] = c[4];
            c
        };
        let big_code: Vec<u64> = {
            let mut c = TAG25H9_CODES.to_vec();
            c[2] = 1 << 25;
            c
        };
        let cases: Vec<(String, &str)> = vec![
            (json_with("nbits", "65"), "nbits"),
            (json_with("nbits", "24"), "bit_x"),
            (json_with("nbits", "\"25\""), "nbits"),
            (json_with("bit_x", "[1,2,3]"), "bit_x"),
            (json_with("bit_x", &format!("{bad_x:?}")), "bit_x[3]"),
            (json_with("bit_y", "[1,2,3,-4]"), "bit_y[3]"),
            (json_with("codes", &format!("{dup_codes:?}")), "codes[20]"),
            (json_with("codes", &format!("{big_code:?}")), "codes[2]"),
            (json_with("ncodes", "36"), "ncodes"),
            (json_with("h", ""), "h"),
            (json_with("colour", "1"), "colour"),
            ("[1, 2]".to_owned(), "document"),
            ("{\"name\": ".to_owned(), "JSON"),
        ];
        for (s, field) in cases {
            let e = TagFamily::from_json_str(&s).unwrap_err().to_string();
            assert!(e.contains(field), "error {e:?} should name {field}");
        }
    }

    #[test]
    fn rotation_breaking_layout_is_rejected() {
        let mut f = TagFamily::tag25h9();
        // Moving bit 24 (the centre cell) off-centre breaks the rotational symmetry of the layout.
        f.bit_x[24] = 4;
        f.bit_y[24] = 4;
        assert!(f.validate().is_err());
    }
}
