//! Bilinear sampling of per-pixel maps at continuous pixel coordinates (pixel centres at
//! +0.5), returning the four taps so callers can scatter gradients, and the gradient of the
//! sampled value with respect to the sample position.

/// Four taps of a bilinear sample: flat pixel indices and weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bilinear {
    pub idx: [usize; 4],
    pub w: [f64; 4],
    /// Fractional position inside the 2x2 cell.
    pub fx: f64,
    pub fy: f64,
}

impl Bilinear {
    /// Taps for continuous pixel coordinates (u, v) in a w x h map, or None when the 2x2
    /// support leaves the image (no extrapolation).
    pub fn at(u: f64, v: f64, w: usize, h: usize) -> Option<Bilinear> {
        let (x, y) = (u - 0.5, v - 0.5);
        if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64) {
            return None;
        }
        let (x0, y0) = ((x.floor() as usize).min(w.saturating_sub(2)), (y.floor() as usize).min(h.saturating_sub(2)));
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        Some(Bilinear {
            idx: [y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1],
            w: [(1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy],
            fx,
            fy,
        })
    }

    pub fn sample<T: Copy + Into<f64>>(&self, map: &[T]) -> f64 {
        (0..4).map(|k| self.w[k] * map[self.idx[k]].into()).sum()
    }

    /// d(sample)/du and d(sample)/dv.
    pub fn grad_uv<T: Copy + Into<f64>>(&self, map: &[T]) -> (f64, f64) {
        let v = |k: usize| map[self.idx[k]].into();
        let du = (v(1) - v(0)) * (1.0 - self.fy) + (v(3) - v(2)) * self.fy;
        let dv = (v(2) - v(0)) * (1.0 - self.fx) + (v(3) - v(1)) * self.fx;
        (du, dv)
    }

    /// Nearest of the four taps.
    pub fn nearest(&self) -> usize {
        self.idx[(self.fx >= 0.5) as usize + 2 * (self.fy >= 0.5) as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_is_exact_at_centres_and_for_planes() {
        let (w, h) = (5, 4);
        let map: Vec<f64> = (0..w * h).map(|i| 2.0 * (i % w) as f64 + 3.0 * (i / w) as f64 + 1.0).collect();
        let b = Bilinear::at(2.5, 1.5, w, h).unwrap();
        assert_eq!(b.sample(&map), map[7]);
        let b = Bilinear::at(3.2, 2.9, w, h).unwrap();
        assert!((b.sample(&map) - (2.0 * 2.7 + 3.0 * 2.4 + 1.0)).abs() < 1e-12);
        assert_eq!(b.grad_uv(&map), (2.0, 3.0));
        // Last pixel centre is still inside; beyond it is not.
        assert!(Bilinear::at(4.5, 3.5, w, h).is_some());
        assert!(Bilinear::at(4.6, 3.5, w, h).is_none());
        assert!(Bilinear::at(0.4, 1.0, w, h).is_none());
    }
}
