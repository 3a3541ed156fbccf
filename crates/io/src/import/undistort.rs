//! Distorted photographs to pinhole images at import (issue 19), as COLMAP's image undistorter
//! and the public UniFusion / MonoFusion preprocessing do: every output pixel's ray goes through
//! the lens model (`uf_geom::lens`) to the source image and is sampled there bilinearly. Output
//! pixels whose ray leaves the source image are black.

use crate::images::RgbImage;
use uf_geom::lens::Intrinsics;
use uf_geom::sampling::Bilinear;

/// What an importer writes for a source camera: pinhole intrinsics (fx, fy, cx, cy), the image
/// size, and the resampling from the source images when the lens distorts or the size changes.
#[derive(Clone, Debug)]
pub struct Pinhole {
    pub k: (f64, f64, f64, f64),
    pub size: (usize, usize),
    pub remap: Option<std::sync::Arc<Undistort>>,
}

impl Pinhole {
    /// For a camera with intrinsics `k` calibrated at `calib_size` whose images are `found` in
    /// size, written at `out` (default: `found`). `k` is first scaled to the images found (a
    /// calibration may be of the full-resolution originals).
    pub fn of(k: &Intrinsics, calib_size: (usize, usize), found: (usize, usize), out: Option<(usize, usize)>) -> Pinhole {
        let mut k = k.clone();
        let (sx, sy) = (found.0 as f64 / calib_size.0 as f64, found.1 as f64 / calib_size.1 as f64);
        (k.fx, k.fy, k.cx, k.cy) = (k.fx * sx, k.fy * sy, k.cx * sx, k.cy * sy);
        let size = out.unwrap_or(found);
        let remap = (!k.lens.is_identity() || size != found).then(|| std::sync::Arc::new(Undistort::new(&k, found, size)));
        Pinhole { k: remap.as_ref().map_or((k.fx, k.fy, k.cx, k.cy), |u| u.out_k), size, remap }
    }
}

/// A per-pixel resampling map from a distorted source camera to a pinhole output camera.
#[derive(Clone, Debug)]
pub struct Undistort {
    pub src_size: (usize, usize),
    pub out_size: (usize, usize),
    /// Output pinhole intrinsics (fx, fy, cx, cy), COLMAP pixel convention (centres at +0.5).
    pub out_k: (f64, f64, f64, f64),
    /// Source continuous pixel position per output pixel, NaN where the ray leaves the source.
    map: Vec<[f64; 2]>,
}

impl Undistort {
    /// The map from `src` (at `src_size`) to a pinhole camera of `out_size` whose intrinsics are
    /// the source's pinhole part scaled to that size (the same image when the sizes agree).
    pub fn new(src: &Intrinsics, src_size: (usize, usize), out_size: (usize, usize)) -> Undistort {
        let (sx, sy) = (out_size.0 as f64 / src_size.0 as f64, out_size.1 as f64 / src_size.1 as f64);
        let out_k = (src.fx * sx, src.fy * sy, src.cx * sx, src.cy * sy);
        let (w, h) = out_size;
        let (sw, sh) = (src_size.0 as f64, src_size.1 as f64);
        let map = (0..w * h)
            .map(|i| {
                let x = ((i % w) as f64 + 0.5 - out_k.2) / out_k.0;
                let y = ((i / w) as f64 + 0.5 - out_k.3) / out_k.1;
                let (xd, yd) = src.lens.distort(x, y);
                let (u, v) = (src.fx * xd + src.cx, src.fy * yd + src.cy);
                if u >= 0.0 && v >= 0.0 && u <= sw && v <= sh {
                    [u, v]
                } else {
                    [f64::NAN; 2]
                }
            })
            .collect();
        Undistort { src_size, out_size, out_k, map }
    }

    /// Fraction of output pixels that see the source image.
    pub fn valid_fraction(&self) -> f64 {
        self.map.iter().filter(|p| !p[0].is_nan()).count() as f64 / self.map.len().max(1) as f64
    }

    /// Bilinear taps of output pixel i in the source, the position clamped half a pixel inside
    /// the border (the border pixels extend to the image edge).
    fn taps(&self, i: usize) -> Option<Bilinear> {
        let [u, v] = self.map[i];
        if u.is_nan() {
            return None;
        }
        let (sw, sh) = self.src_size;
        Bilinear::at(u.clamp(0.5, sw as f64 - 0.5), v.clamp(0.5, sh as f64 - 0.5), sw, sh)
    }

    /// The pinhole image of a source image of `src_size`.
    pub fn image(&self, src: &RgbImage) -> RgbImage {
        debug_assert_eq!((src.width, src.height), self.src_size);
        let (w, h) = self.out_size;
        let mut out = RgbImage::new(w, h);
        for i in 0..w * h {
            if let Some(t) = self.taps(i) {
                for c in 0..3 {
                    out.data[3 * i + c] = (0..4).map(|k| t.w[k] as f32 * src.data[3 * t.idx[k] + c]).sum();
                }
            }
        }
        out
    }

    /// The pinhole version of a source mask (nearest tap: masks stay binary).
    pub fn mask(&self, src: &[bool]) -> Vec<bool> {
        (0..self.out_size.0 * self.out_size.1).map(|i| self.taps(i).is_some_and(|t| src[t.nearest()])).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use uf_geom::lens::Lens;

    #[test]
    fn a_pinhole_source_at_its_own_size_is_reproduced_exactly() {
        let k = Intrinsics { fx: 30.0, fy: 31.0, cx: 20.0, cy: 15.0, lens: Lens::Pinhole };
        let u = Undistort::new(&k, (40, 30), (40, 30));
        let mut img = RgbImage::new(40, 30);
        for (i, v) in img.data.iter_mut().enumerate() {
            *v = ((i * 37) % 101) as f32 / 100.0;
        }
        let out = u.image(&img);
        assert!(out.data.iter().zip(&img.data).all(|(a, b)| (a - b).abs() < 1e-6));
        assert_eq!(u.valid_fraction(), 1.0);
    }

    #[test]
    fn barrel_distortion_maps_corners_inwards() {
        // k1 < 0 (barrel): a pinhole corner ray lands nearer the centre of the source.
        let k =
            Intrinsics { fx: 30.0, fy: 30.0, cx: 20.0, cy: 15.0, lens: Lens::RadTan { k: [-0.2, 0.0, 0.0, 0.0, 0.0, 0.0], p: [0.0; 2] } };
        let u = Undistort::new(&k, (40, 30), (40, 30));
        let [x, y] = u.map[0];
        assert!(x > 0.5 && y > 0.5, "{x} {y}");
        assert_eq!(u.valid_fraction(), 1.0);
    }
}
