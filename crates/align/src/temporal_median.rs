//! Colour-guided temporal weighted median of one view's depth maps (our change, not in the
//! paper; `AlignConfig::temporal_median_frames`, 0 = off).
//!
//! The cameras of a scene are fixed, so a pixel whose colour stays the same from one frame to
//! the next most likely sees the same surface, at the same depth. Stage 1's field holds what
//! the prior got wrong in one frame only: a moving figure's scale of its own each frame, and
//! the per-frame part of the init's error. Each pixel takes the weighted median of its depth
//! over frames t - K .. t + K, weights exp(-|c_s - c_t|^2 / (2 s_c^2) - (s - t)^2 / (2 K^2)),
//! the colours being that pixel's in frames s and t: where the colour changes (something moved
//! in or out) the other frame has no say, and a median keeps a real change of depth sharp.
//! Frames outside the sequence are not used (no replication). With a spatial radius the
//! window also holds the pixels around (`temporal_median_radius`): a figure that moves
//! between frames keeps its own surface at a neighbouring pixel, which the colour finds.
//! Pixels without a positive, finite depth are left as they are and take no part in the other
//! frames' medians.

use crate::prior_median::{valid, GuidedMedian};

/// Filters `depths` (one per frame, `w` x `h` row-major) guided by `rgb` (per frame, 3
/// interleaved channels per pixel, [0, 1]) over frames t - `frames` .. t + `frames` and, with
/// `radius` > 0, the (2 `radius` + 1)^2 pixels around each (spatial weight
/// exp(-|dx|^2 / (2 radius^2)), borders replicated, as in `prior_median`); `frames` 0 returns
/// them unchanged.
pub fn filter(depths: &[Vec<f32>], rgb: &[&[f32]], w: usize, h: usize, frames: usize, radius: usize, colour_sigma: f64) -> Vec<Vec<f32>> {
    assert_eq!(depths.len(), rgb.len());
    let t_len = depths.len();
    if frames == 0 || t_len < 2 {
        return depths.to_vec();
    }
    assert!(depths.iter().all(|d| d.len() == w * h) && rgb.iter().all(|c| c.len() == 3 * w * h));
    let inv_t = 1.0 / (2.0 * (frames * frames) as f64);
    let values: Vec<&[f32]> = depths.iter().map(|d| d.as_slice()).collect();
    let mut m = GuidedMedian::new(w, h, radius, colour_sigma, 2 * frames + 1);
    let mut out = depths.to_vec();
    for t in 0..t_len {
        // Each frame's exponent (s - t)^2 / (2 K^2), frames outside the sequence left out.
        let near: Vec<(usize, f64)> =
            (t.saturating_sub(frames)..=(t + frames).min(t_len - 1)).map(|s| (s, (s as f64 - t as f64).powi(2) * inv_t)).collect();
        for p in 0..w * h {
            if valid(depths[t][p]) {
                out[t][p] = m.median(&values, rgb, t, &near, p);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_depth_that_jumps_in_one_frame_under_the_same_colour_is_restored() {
        // 7 frames of 4 pixels, one colour throughout: frame 3 carries a 30 % scale error (a
        // figure's per-frame prior scale). With K = 2 its window holds frames 1-5, four of
        // them at the true depth: the weighted median is the true depth, whatever the weights.
        let truth = [1.0f32, 2.0, 3.0, 4.0];
        let mut d: Vec<Vec<f32>> = (0..7).map(|_| truth.to_vec()).collect();
        d[3] = truth.iter().map(|z| 1.3 * z).collect();
        let grey = vec![0.5f32; 12];
        let rgb: Vec<&[f32]> = (0..7).map(|_| grey.as_slice()).collect();
        let f = filter(&d, &rgb, 4, 1, 2, 0, 0.05);
        assert!(f.iter().all(|fr| fr == &truth), "{f:?}");
        // K = 0 is the identity.
        assert_eq!(filter(&d, &rgb, 4, 1, 0, 0, 0.05), d);
    }

    #[test]
    fn a_change_of_colour_keeps_a_real_change_of_depth() {
        // One pixel: a wall (depth 4, blue) in frames 0-6, except frame 3, where a figure
        // passes (depth 2, red). The colours differ by |dc|^2 = 1.13, so between the two the
        // weight is exp(-1.13 / 0.005) ~ 0: frame 3 keeps the figure and the others the wall.
        let z: Vec<Vec<f32>> = (0..7).map(|t| vec![if t == 3 { 2.0 } else { 4.0 }]).collect();
        let (blue, red) = ([0.1f32, 0.3, 0.8], [0.9f32, 0.2, 0.1]);
        let rgb: Vec<&[f32]> = (0..7).map(|t| if t == 3 { &red[..] } else { &blue[..] }).collect();
        assert_eq!(filter(&z, &rgb, 1, 1, 3, 0, 0.05), z);
        // Without guidance (one colour) frame 3's window is six walls against one figure, and
        // the figure is erased: the colour is what keeps it.
        let one = [0.5f32; 3];
        let grey: Vec<&[f32]> = (0..7).map(|_| &one[..]).collect();
        assert_eq!(filter(&z, &grey, 1, 1, 3, 0, 0.05)[3][0], 4.0);
    }

    #[test]
    fn with_a_radius_the_neighbours_of_the_same_colour_vote_too() {
        // 5 x 5 pixels, one colour, 3 frames: the centre pixel is 30 % off in every frame, so
        // over time alone it stays off; with radius 1 its 3 x 3 x 3 window holds 24 true
        // values against 3 wrong ones and the median is the truth.
        let mut d: Vec<Vec<f32>> = (0..3).map(|_| vec![2.0f32; 25]).collect();
        d.iter_mut().for_each(|f| f[12] = 2.6);
        let grey = vec![0.5f32; 75];
        let rgb: Vec<&[f32]> = (0..3).map(|_| grey.as_slice()).collect();
        assert!(filter(&d, &rgb, 5, 5, 1, 0, 0.05).iter().all(|f| f[12] == 2.6));
        assert!(filter(&d, &rgb, 5, 5, 1, 1, 0.05).iter().all(|f| f.iter().all(|&z| z == 2.0)));
    }

    #[test]
    fn pixels_without_a_depth_stay_as_they_are_and_do_not_vote() {
        let mut d: Vec<Vec<f32>> = (0..7).map(|_| vec![2.0f32, 3.0]).collect();
        d[1][0] = 0.0;
        d[2][0] = f32::NAN;
        // A lone outlier: frame 4's window (2-6) holds it and three valid frames at 2.0
        // (weights exp(-1/8), exp(-1/8), exp(-4/8): 2.37 of 3.37), so it is voted down.
        d[4][0] = 50.0;
        let grey = [0.5f32; 6];
        let rgb: Vec<&[f32]> = (0..7).map(|_| &grey[..]).collect();
        let f = filter(&d, &rgb, 2, 1, 2, 0, 0.1);
        assert_eq!(f[1][0], 0.0);
        assert!(f[2][0].is_nan());
        assert_eq!(f[4][0], 2.0);
        assert!(f.iter().all(|fr| fr[1] == 3.0));
    }
}
