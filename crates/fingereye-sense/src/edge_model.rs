//! The blurred-edge model that removes the bias of gradient-peak edge locations next to a tag.
//!
//! A tag's outer edge (black border → white quiet zone) is flanked by two more edges a few pixels away:
//! the end of the quiet zone (white → background or a neighbouring tag) outside, and white data bits
//! inside the one-cell black border. Under a blur of σ ≈ 1.5 px these neighbouring edges pull the
//! steepest-gradient point by up to 0.3 px. Along the edge normal the image derivative is
//!
//! ```text
//! D(x) = A·g(x − x₀) − B·g(x − x₀ − w_q) − C·g(x − x₀ + w_b),   g(y) = exp(−y²/2σ²)
//! ```
//!
//! with A the black-to-white step, B the white-to-next step at the quiet zone's end (w_q outside), and
//! C the (along-edge blurred) white data bits at w_b inside. Its peak sits at x₀ + δ(σ, A, B, C, w_q, w_b),
//! independent of x₀, so the edge is the measured peak minus δ. The levels come from three image samples
//! per edge point and σ from the measured widths of the gradient peaks, both through the same model.

/// Standard normal CDF (Abramowitz–Stegun 7.1.26 erf, |error| < 1.5e-7).
#[inline]
pub fn phi_exact(x: f64) -> f64 {
    let z = x * std::f64::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z.abs());
    let poly = ((((1.061_405_429 * t - 1.453_152_027) * t + 1.421_413_741) * t - 0.284_496_736)
        * t
        + 0.254_829_592)
        * t;
    let erf = 1.0 - poly * (-z * z).exp();
    0.5 * (1.0 + erf.copysign(z))
}

/// Table steps per unit of x for [`phi`].
const PHI_STEPS: f64 = 64.0;
/// Table half-range: Φ is 0 or 1 to 1e-9 beyond ±6.
const PHI_RANGE: f64 = 6.0;

/// Standard normal CDF from a table with linear interpolation (|error| < 1e-5): the tracker evaluates
/// it tens of thousands of times a frame.
#[inline]
pub fn phi(x: f64) -> f64 {
    static TABLE: std::sync::OnceLock<Vec<f64>> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let n = (2.0 * PHI_RANGE * PHI_STEPS) as usize + 2;
        (0..n)
            .map(|i| phi_exact(i as f64 / PHI_STEPS - PHI_RANGE))
            .collect()
    });
    if !(x > -PHI_RANGE) {
        return 0.0;
    }
    if x >= PHI_RANGE {
        return 1.0;
    }
    let u = (x + PHI_RANGE) * PHI_STEPS;
    let i = u as usize;
    let f = u - i as f64;
    table[i] + (table[i + 1] - table[i]) * f
}

/// Geometry of one edge sample along its outward pixel normal, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeGeometry {
    /// Width of the white band outside the edge (the quiet zone, or up to a neighbouring tag).
    pub white_px: f64,
    /// Width of the black border inside the edge (one cell).
    pub border_px: f64,
    /// Whether the band ends at another tag's black square (else at the background).
    pub next_black: bool,
}

/// Image levels sampled around one edge point, DN.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelSamples {
    /// At the middle of the black border (−border_px/2).
    pub mid_black: f64,
    /// At the middle of the white band (+white_px/2).
    pub mid_white: f64,
    /// Beyond the white band, at `far_px` from the edge.
    pub far: f64,
    /// Where `far` was sampled, px.
    pub far_px: f64,
}

/// The three step amplitudes of the model, DN.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Steps {
    /// Black → white at the edge.
    pub a: f64,
    /// White → next level at the end of the white band.
    pub b: f64,
    /// White data bits → black border, inside (already weighted by their along-edge coverage).
    pub c: f64,
}

/// Recovers the step amplitudes from the three level samples: a 3×3 linear solve for the black, white
/// and next levels with the blur leak of each edge into each sample accounted for.
pub fn steps_from_levels(
    geom: &EdgeGeometry,
    lv: &LevelSamples,
    coverage: f64,
    sigma: f64,
) -> Option<Steps> {
    let s = sigma.max(0.2);
    let pb = phi(-geom.border_px / (2.0 * s));
    let pw = phi(-geom.white_px / (2.0 * s));
    let pf = phi(-(lv.far_px - geom.white_px) / s);
    // Unknowns [L_black, L_white, L_next]; with a neighbouring black square L_next = L_black.
    let k = 1.0 + coverage;
    let m = if geom.next_black {
        // Two unknowns: use mid_black and mid_white (far sits on the neighbour's black).
        let a11 = 1.0 - k * pb;
        let a12 = k * pb;
        let a21 = 2.0 * pw;
        let a22 = 1.0 - 2.0 * pw;
        let det = a11 * a22 - a12 * a21;
        if det.abs() < 1e-9 {
            return None;
        }
        let lb = (lv.mid_black * a22 - a12 * lv.mid_white) / det;
        let lw = (a11 * lv.mid_white - a21 * lv.mid_black) / det;
        (lb, lw, lb)
    } else {
        let a = nalgebra::Matrix3::new(
            1.0 - k * pb,
            k * pb,
            0.0,
            pw,
            1.0 - 2.0 * pw,
            pw,
            0.0,
            pf,
            1.0 - pf,
        );
        let x = a
            .lu()
            .solve(&nalgebra::Vector3::new(lv.mid_black, lv.mid_white, lv.far))?;
        (x[0], x[1], x[2])
    };
    let (lb, lw, ln) = m;
    let a = lw - lb;
    if !(a > 0.0) {
        return None;
    }
    Some(Steps {
        a,
        b: (lw - ln).clamp(-0.5 * a, 1.5 * a),
        c: coverage * a,
    })
}

/// Offset δ of the model's gradient peak from the true edge, and the peak's log-parabola width, px.
pub fn peak_offset(geom: &EdgeGeometry, st: &Steps, sigma: f64) -> (f64, f64) {
    let s2 = sigma * sigma;
    let (wq, wb) = (geom.white_px, geom.border_px);
    let terms = |x: f64| {
        let (ya, yb, yc) = (x, x - wq, x + wb);
        let (ga, gb, gc) = (
            (-ya * ya / (2.0 * s2)).exp(),
            (-yb * yb / (2.0 * s2)).exp(),
            (-yc * yc / (2.0 * s2)).exp(),
        );
        let d0 = st.a * ga - st.b * gb - st.c * gc;
        let d1 = -st.a * ya * ga + st.b * yb * gb + st.c * yc * gc; // × 1/σ²
        let d2 = -st.a * (1.0 - ya * ya / s2) * ga
            + st.b * (1.0 - yb * yb / s2) * gb
            + st.c * (1.0 - yc * yc / s2) * gc; // × 1/σ²
        (d0, d1, d2)
    };
    let mut x = 0.0;
    for _ in 0..5 {
        let (_, d1, d2) = terms(x);
        if !(d2 < 0.0) {
            break;
        }
        let step = -d1 / d2;
        x = (x + step).clamp(-1.0, 1.0);
        if step.abs() < 1e-6 {
            break;
        }
    }
    let (d0, _, d2) = terms(x);
    let width = if d2 < 0.0 && d0 > 0.0 {
        (d0 * s2 / -d2).sqrt()
    } else {
        sigma
    };
    (x, width)
}

/// Blur-weighted fraction of white data cells beside the border at an edge sample: `intervals` are the
/// white stretches along the edge relative to the sample, in pixels.
pub fn inner_coverage(intervals: &[(f64, f64)], sigma: f64) -> f64 {
    let s = sigma.max(0.2);
    intervals
        .iter()
        .map(|&(u0, u1)| phi(u1 / s) - phi(u0 / s))
        .sum::<f64>()
        .clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phi_table_matches_the_closed_form() {
        for i in -800..=800 {
            let x = i as f64 / 100.0;
            assert!((phi(x) - phi_exact(x)).abs() < 1e-5, "x = {x}");
        }
        assert_eq!(phi(f64::NAN), 0.0);
    }

    #[test]
    fn phi_known_values() {
        assert!((phi(0.0) - 0.5).abs() < 1e-7);
        assert!((phi_exact(1.0) - 0.841_344_746).abs() < 2e-7);
        assert!((phi_exact(-2.0) - 0.022_750_132).abs() < 2e-7);
        assert!((phi(1.0) - 0.841_344_746).abs() < 1e-5);
    }

    /// Numerically differentiates a sampled 1-D profile of three blurred steps and checks that the
    /// model's δ is where the discrete gradient peaks.
    #[test]
    fn peak_offset_matches_a_sampled_profile() {
        let geom = EdgeGeometry {
            white_px: 3.2,
            border_px: 4.5,
            next_black: false,
        };
        for &sigma in &[0.8, 1.2, 1.6, 2.0] {
            let (lb, lw, ln, cov) = (20.0, 200.0, 90.0, 0.7);
            let prof = |x: f64| {
                lb + (lw - lb) * phi_exact(x / sigma)
                    - (lw - ln) * phi_exact((x - geom.white_px) / sigma)
                    + cov * (lw - lb) * (1.0 - phi_exact((x + geom.border_px) / sigma))
            };
            // Fine search for the steepest point.
            let (mut best, mut bx) = (f64::MIN, 0.0);
            let h = 1e-3;
            let mut x = -1.5;
            while x < 1.5 {
                let g = (prof(x + h) - prof(x - h)) / (2.0 * h);
                if g > best {
                    best = g;
                    bx = x;
                }
                x += 1e-4;
            }
            let st = Steps {
                a: lw - lb,
                b: lw - ln,
                c: cov * (lw - lb),
            };
            let (d, _) = peak_offset(&geom, &st, sigma);
            assert!(
                (d - bx).abs() < 2e-3,
                "σ {sigma}: model δ {d} vs sampled {bx}"
            );
        }
    }

    #[test]
    fn levels_round_trip() {
        let geom = EdgeGeometry {
            white_px: 3.5,
            border_px: 5.0,
            next_black: false,
        };
        let sigma = 1.4;
        let (lb, lw, ln, cov) = (30.0, 210.0, 100.0, 0.5);
        let prof = |x: f64| {
            lb + (lw - lb) * phi_exact(x / sigma)
                - (lw - ln) * phi_exact((x - geom.white_px) / sigma)
                + cov * (lw - lb) * (1.0 - phi_exact((x + geom.border_px) / sigma))
        };
        let lv = LevelSamples {
            mid_black: prof(-2.5),
            mid_white: prof(1.75),
            far: prof(7.0),
            far_px: 7.0,
        };
        let st = steps_from_levels(&geom, &lv, cov, sigma).unwrap();
        assert!((st.a - 180.0).abs() < 3.0, "{st:?}");
        assert!((st.b - 110.0).abs() < 3.0, "{st:?}");
    }
}
