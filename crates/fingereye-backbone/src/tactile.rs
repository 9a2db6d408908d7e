//! W+T tactile maps as backbone images: the same conversion for the summary cache and for a policy in
//! the loop, so that training and evaluation see identical pixels.

/// Contact depth that maps to full white (the paper's d_contact = 1 mm: a cell's response
/// `max(0, d_contact − d)` never exceeds it).
pub const TACTILE_FULL_SCALE_M: f32 = 1e-3;

/// Writes the RGB image (`cells.len() × 3` bytes, grey replicated over the channels) of a tactile map
/// whose cells are contact depths in metres into `out` (cleared first): 0 is black, [`TACTILE_FULL_SCALE_M`]
/// and above white, rounded to the nearest level; non-finite cells are black.
pub fn tactile_rgb(cells: &[f32], out: &mut Vec<u8>) {
    out.clear();
    out.reserve(cells.len() * 3);
    for &c in cells {
        let v = if c.is_finite() {
            ((c / TACTILE_FULL_SCALE_M).clamp(0.0, 1.0) * 255.0).round() as u8
        } else {
            0
        };
        out.extend_from_slice(&[v, v, v]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depths_map_linearly_to_grey_and_saturate_at_full_scale() {
        let mut out = Vec::new();
        tactile_rgb(&[0.0, 0.5e-3, 1e-3, 2e-3, -1e-3, f32::NAN], &mut out);
        assert_eq!(
            out,
            [0, 0, 0, 128, 128, 128, 255, 255, 255, 255, 255, 255, 0, 0, 0, 0, 0, 0]
        );
    }
}
