//! Colour-guided weighted median of the monocular prior (our change, not in the paper;
//! `AlignConfig::prior_median_radius`, 0 = off).
//!
//! A monocular prior's depth edges are soft or bled: near surfaces spread over their
//! silhouettes into what lies behind them, so a band of background pixels carries foreground
//! depth. No affine map or smooth field removes that, and where no second camera sees the band
//! nothing in Stage 1 moves it. The image shows where the edge really is. Each pixel takes the
//! weighted median of the prior over a (2r+1)^2 window, weights
//! exp(-|c_i - c_p|^2 / (2 s_c^2) - |x_i - x_p|^2 / (2 r^2)), so a pixel's depth comes from
//! the neighbours that share its colour: a median keeps an edge sharp where a mean would
//! blur it, and it moves the edge to the colour edge (the weighted median filter of stereo
//! post-processing, e.g. Ma et al., "Constant time weighted median filtering for stereo
//! matching and beyond", ICCV 2013). Borders replicate the edge pixels. Pixels without a
//! positive, finite prior are left as they are and take no part in their neighbours' medians.

/// Filters `prior` (`w` x `h`, row-major) guided by `rgb` (3 interleaved channels, [0, 1]);
/// `radius` 0 returns it unchanged.
pub fn filter(prior: &[f32], rgb: &[f32], w: usize, h: usize, radius: usize, colour_sigma: f64) -> Vec<f32> {
    assert_eq!(prior.len(), w * h);
    assert_eq!(rgb.len(), 3 * w * h);
    if radius == 0 {
        return prior.to_vec();
    }
    let mut m = GuidedMedian::new(w, h, radius, colour_sigma, 1);
    let mut out = prior.to_vec();
    for p in 0..w * h {
        if valid(prior[p]) {
            out[p] = m.median(&[prior], &[rgb], 0, &[(0, 0.0)], p);
        }
    }
    out
}

/// A depth or prior value that takes part in a median: positive and finite.
pub(crate) fn valid(v: f32) -> bool {
    v.is_finite() && v > 0.0
}

/// The colour-guided weighted median of one pixel over a (2r+1)^2 window in one or more
/// frames, shared by this filter and `temporal_median`. The weights are
/// exp(-|c_q - c_p|^2 / (2 s_c^2) - |q - p|^2 / (2 r^2) - e_s), with e_s a per-frame exponent;
/// borders replicated; values that are not `valid` do not vote.
pub(crate) struct GuidedMedian {
    w: usize,
    h: usize,
    r: isize,
    side: usize,
    inv_c: f64,
    /// The spatial exponent per window offset.
    spatial: Vec<f64>,
    window: Vec<(f32, f64)>,
    keys: Vec<u64>,
}

impl GuidedMedian {
    /// `frames`: the most frames one median will read (sizes the buffers).
    pub(crate) fn new(w: usize, h: usize, radius: usize, colour_sigma: f64, frames: usize) -> Self {
        let side = 2 * radius + 1;
        let spatial = (0..side * side)
            .map(|i| {
                let (dx, dy) = ((i % side) as f64 - radius as f64, (i / side) as f64 - radius as f64);
                if radius == 0 {
                    0.0
                } else {
                    (dx * dx + dy * dy) / (2.0 * (radius * radius) as f64)
                }
            })
            .collect();
        let n = side * side * frames;
        GuidedMedian {
            w,
            h,
            r: radius as isize,
            side,
            inv_c: 1.0 / (2.0 * colour_sigma * colour_sigma),
            spatial,
            window: Vec::with_capacity(n),
            keys: Vec::with_capacity(n),
        }
    }

    /// The median at pixel `p` of frame `t` (`values[t][p]` must be `valid`), over the frames
    /// `(s, e_s)` of `frames`; `values` and `rgb` (3 interleaved channels, [0, 1]) per frame.
    pub(crate) fn median(&mut self, values: &[&[f32]], rgb: &[&[f32]], t: usize, frames: &[(usize, f64)], p: usize) -> f32 {
        let (w, h, r) = (self.w, self.h, self.r);
        let (x, y) = (p % w, p / w);
        let cp = &rgb[t][3 * p..3 * p + 3];
        self.window.clear();
        for &(s, es) in frames {
            for dy in -r..=r {
                let yy = (y as isize + dy).clamp(0, h as isize - 1) as usize;
                for dx in -r..=r {
                    let q = yy * w + (x as isize + dx).clamp(0, w as isize - 1) as usize;
                    let z = values[s][q];
                    if !valid(z) {
                        continue;
                    }
                    let cq = &rgb[s][3 * q..3 * q + 3];
                    let dc: f64 = (0..3).map(|k| (cq[k] as f64 - cp[k] as f64).powi(2)).sum();
                    let e = dc * self.inv_c + es + self.spatial[((dy + r) as usize) * self.side + (dx + r) as usize];
                    // The centre pixel weighs 1, so a weight below e^-46 (1e-20) cannot move
                    // the half-weight point: skipped, which also shortens the sort.
                    if e < 46.0 {
                        self.window.push((z, (-e).exp()));
                    }
                }
            }
        }
        weighted_median(&self.window, &mut self.keys)
    }
}

/// The smallest value whose cumulative weight (values in ascending order) reaches half the
/// total. Non-empty input of positive, finite values, whose bit patterns order as the values
/// do: each item is sorted as one u64 (value bits, index), much cheaper than comparing floats.
fn weighted_median(items: &[(f32, f64)], keys: &mut Vec<u64>) -> f32 {
    keys.clear();
    keys.extend(items.iter().enumerate().map(|(i, it)| ((it.0.to_bits() as u64) << 32) | i as u64));
    keys.sort_unstable();
    let half = 0.5 * items.iter().map(|i| i.1).sum::<f64>();
    let mut acc = 0.0;
    for &k in keys.iter() {
        let it = items[(k & 0xffff_ffff) as usize];
        acc += it.1;
        if acc >= half {
            return it.0;
        }
    }
    items[(keys[keys.len() - 1] & 0xffff_ffff) as usize].0
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A near square (disparity `near`) on a far background, its colour edge at columns
    /// [lo, hi), rows [lo, hi); the prior's square is `grow` pixels larger on every side.
    fn bled(n: usize, lo: usize, hi: usize, grow: usize, near: f32, far: f32) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let inside = |x: usize, y: usize, g: usize| x + g >= lo && x < hi + g && y + g >= lo && y < hi + g;
        let mut truth = vec![far; n * n];
        let mut prior = vec![far; n * n];
        let mut rgb = vec![0.0f32; 3 * n * n];
        for y in 0..n {
            for x in 0..n {
                let i = y * n + x;
                if inside(x, y, 0) {
                    truth[i] = near;
                    rgb[3 * i..3 * i + 3].copy_from_slice(&[0.9, 0.2, 0.1]);
                } else {
                    rgb[3 * i..3 * i + 3].copy_from_slice(&[0.1, 0.3, 0.8]);
                }
                if inside(x, y, grow) {
                    prior[i] = near;
                }
            }
        }
        (truth, prior, rgb)
    }

    #[test]
    fn a_bled_edge_moves_back_to_the_colour_edge() {
        let (truth, prior, rgb) = bled(24, 8, 16, 2, 0.5, 0.2);
        let wrong = |d: &[f32]| d.iter().zip(&truth).filter(|(a, b)| a != b).count();
        // The 8 x 8 square grown by 2 on every side: 12 x 12 - 8 x 8 pixels are wrong.
        assert_eq!(wrong(&prior), 12 * 12 - 8 * 8);
        // The colours differ by ~1, so a pixel's weight on the other side of the colour edge
        // is exp(-1 / 0.005) ~ 0 and its median comes from its own colour alone. Next to the
        // edge the bled pixels of its own colour lie at offsets 0 and -1 across the edge and
        // the true ones at -2 ... -r: with r = 5 the true ones outweigh them
        // (sum exp(-d^2 / 50), d = 2..5: 3.09 against 1.98), so every pixel is restored.
        let f = filter(&prior, &rgb, 24, 24, 5, 0.05);
        assert_eq!(wrong(&f), 0, "{f:?}");
        // With r = 3 the pixel next to the edge stays bled (1.41 against 1.95), the rest is
        // restored: fewer wrong pixels, not none.
        let f3 = wrong(&filter(&prior, &rgb, 24, 24, 3, 0.05));
        assert!(f3 > 0 && f3 < 12 * 12 - 8 * 8, "{f3}");
        // Without colour guidance (one colour) the bled sides stay where they are: left of
        // the square, in its middle rows, 77 of the 121 window pixels carry the grown
        // square's value. The guidance is what moves them.
        let grey = filter(&prior, &vec![0.5f32; rgb.len()], 24, 24, 5, 0.05);
        for (x, y) in [(6, 11), (7, 11), (6, 12), (7, 12)] {
            assert_eq!((grey[y * 24 + x], truth[y * 24 + x]), (0.5, 0.2), "({x}, {y})");
        }
    }

    #[test]
    fn a_linear_ramp_of_one_colour_is_unchanged_inside_and_radius_zero_is_the_identity() {
        let (w, h) = (20, 12);
        let prior: Vec<f32> = (0..w * h).map(|i| 0.1 + 0.01 * (i % w) as f32).collect();
        let rgb = vec![0.4f32; 3 * w * h];
        let r = 2;
        let f = filter(&prior, &rgb, w, h, r, 0.05);
        // Symmetric weights on a ramp: the values below and above the centre weigh the same,
        // so the weighted median is the centre value, away from the replicated borders.
        for y in 0..h {
            for x in r..w - r {
                assert_eq!(f[y * w + x], prior[y * w + x], "({x}, {y})");
            }
        }
        assert_eq!(filter(&prior, &rgb, w, h, 0, 0.05), prior);
    }

    #[test]
    fn pixels_without_a_prior_stay_as_they_are_and_do_not_vote() {
        let (w, h) = (9, 9);
        let mut prior = vec![0.3f32; w * h];
        prior[40] = 0.0;
        prior[41] = f32::NAN;
        prior[39] = -1.0;
        let rgb = vec![0.5f32; 3 * w * h];
        let f = filter(&prior, &rgb, w, h, 2, 0.1);
        assert_eq!(f[40], 0.0);
        assert!(f[41].is_nan());
        assert_eq!(f[39], -1.0);
        // Every valid pixel's window holds only 0.3 among its valid values.
        assert!(f.iter().enumerate().filter(|(i, _)| ![39, 40, 41].contains(i)).all(|(_, &v)| v == 0.3));
    }

    #[test]
    fn the_weighted_median_takes_the_value_where_half_the_weight_is_reached() {
        let k = &mut Vec::new();
        assert_eq!(weighted_median(&[(3.0f32, 1.0), (1.0, 1.0), (2.0, 5.0)], k), 2.0);
        assert_eq!(weighted_median(&[(3.0f32, 10.0), (1.0, 1.0), (2.0, 1.0)], k), 3.0);
        assert_eq!(weighted_median(&[(1.0f32, 1.0), (2.0, 1.0)], k), 1.0);
        // Bit patterns order positive floats as their values, across exponents.
        assert_eq!(weighted_median(&[(1e-30f32, 1.0), (2.5, 1.0), (1e30, 1.0), (0.75, 1.0), (3.0, 0.5)], k), 2.5);
    }
}
