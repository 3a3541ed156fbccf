//! Corner features and patch correlation for matching with known cameras: Shi–Tomasi corners,
//! zero-mean normalised patch descriptors (NCC = dot product), and a local NCC search that
//! follows a patch from one frame to the next within a camera.

use uf_io::RgbImage;

/// Patch half-size: 11 x 11 patches.
pub const R: usize = 5;
const N: usize = (2 * R + 1) * (2 * R + 1);

/// Luma image (Rec. 601 weights) in [0, 1].
#[derive(Clone, Debug)]
pub struct Grey {
    pub w: usize,
    pub h: usize,
    pub v: Vec<f32>,
}

impl Grey {
    pub fn from_rgb(img: &RgbImage) -> Grey {
        let v = img.data.chunks_exact(3).map(|p| 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2]).collect();
        Grey { w: img.width, h: img.height, v }
    }
    fn at(&self, x: usize, y: usize) -> f32 {
        self.v[y * self.w + x]
    }
}

/// Zero-mean, unit-norm patch centred at integer pixel (x, y); None for flat patches or when the
/// patch leaves the image.
pub fn descriptor(g: &Grey, x: usize, y: usize) -> Option<Vec<f32>> {
    if x < R || y < R || x + R >= g.w || y + R >= g.h {
        return None;
    }
    let mut d = Vec::with_capacity(N);
    for yy in y - R..=y + R {
        d.extend_from_slice(&g.v[yy * g.w + x - R..=yy * g.w + x + R]);
    }
    // Below ~1 grey level of contrast per pixel the correlation is noise.
    normalise(d, 1e-2 * (N as f32).sqrt() / 255.0 * 4.0)
}

/// Zero mean, unit norm; None when the norm after removing the mean is below `min_norm`.
pub fn normalise(mut v: Vec<f32>, min_norm: f32) -> Option<Vec<f32>> {
    let mean = v.iter().sum::<f32>() / v.len() as f32;
    v.iter_mut().for_each(|x| *x -= mean);
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if norm < min_norm {
        return None;
    }
    v.iter_mut().for_each(|x| *x /= norm);
    Some(v)
}

pub fn ncc(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Shi–Tomasi corners: smallest eigenvalue of the 5x5 structure tensor of central-difference
/// gradients, 7x7 non-maximum suppression, at least 1 % of the strongest response; strongest
/// `max_n` first. Returned as integer pixels far enough from the border for a descriptor.
pub fn corners(g: &Grey, max_n: usize) -> Vec<(usize, usize)> {
    let (w, h) = (g.w, g.h);
    if w < 2 * R + 3 || h < 2 * R + 3 {
        return Vec::new();
    }
    let mut gx = vec![0f32; w * h];
    let mut gy = vec![0f32; w * h];
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            gx[y * w + x] = 0.5 * (g.at(x + 1, y) - g.at(x - 1, y));
            gy[y * w + x] = 0.5 * (g.at(x, y + 1) - g.at(x, y - 1));
        }
    }
    let mut score = vec![0f32; w * h];
    for y in 3..h - 3 {
        for x in 3..w - 3 {
            let (mut a, mut b, mut c) = (0f32, 0f32, 0f32);
            for yy in y - 2..=y + 2 {
                for xx in x - 2..=x + 2 {
                    let (u, v) = (gx[yy * w + xx], gy[yy * w + xx]);
                    a += u * u;
                    b += u * v;
                    c += v * v;
                }
            }
            score[y * w + x] = 0.5 * (a + c) - (0.25 * (a - c) * (a - c) + b * b).sqrt();
        }
    }
    let best = score.iter().cloned().fold(0f32, f32::max);
    let mut out = Vec::new();
    for y in R + 1..h - R - 1 {
        for x in R + 1..w - R - 1 {
            let s = score[y * w + x];
            if s < 0.01 * best || s <= 0.0 {
                continue;
            }
            let is_max = (y.saturating_sub(3)..=(y + 3).min(h - 1)).all(|yy| {
                (x.saturating_sub(3)..=(x + 3).min(w - 1))
                    .all(|xx| (xx, yy) == (x, y) || score[yy * w + xx] < s || (score[yy * w + xx] == s && (yy, xx) > (y, x)))
            });
            if is_max {
                out.push((s, x, y));
            }
        }
    }
    out.sort_by(|a, b| b.0.total_cmp(&a.0).then((a.2, a.1).cmp(&(b.2, b.1))));
    out.into_iter().take(max_n).map(|(_, x, y)| (x, y)).collect()
}

/// Best NCC position of descriptor `d` in `g` within `radius` pixels of (x, y): (x', y', ncc).
pub fn search(g: &Grey, d: &[f32], x: usize, y: usize, radius: usize) -> Option<(usize, usize, f32)> {
    let mut best: Option<(usize, usize, f32)> = None;
    for yy in y.saturating_sub(radius)..=(y + radius).min(g.h.saturating_sub(1)) {
        for xx in x.saturating_sub(radius)..=(x + radius).min(g.w.saturating_sub(1)) {
            if let Some(e) = descriptor(g, xx, yy) {
                let s = ncc(d, &e);
                if best.is_none_or(|b| s > b.2) {
                    best = Some((xx, yy, s));
                }
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn checker(w: usize, h: usize, ox: usize, oy: usize) -> Grey {
        let v = (0..w * h).map(|i| {
            let (x, y) = ((i % w + ox) / 8, (i / w + oy) / 8);
            if (x + y) % 2 == 0 {
                0.2
            } else {
                0.8
            }
        });
        Grey { w, h, v: v.collect() }
    }

    #[test]
    fn corners_sit_on_checker_crossings_and_search_recovers_a_shift() {
        let g = checker(64, 48, 0, 0);
        let c = corners(&g, 100);
        assert!(!c.is_empty());
        for &(x, y) in &c {
            // Crossings lie between pixels 8k-1 and 8k; the 5x5 structure window may move the
            // maximum by up to 2 pixels from there.
            let near = |v: usize| matches!(v % 8, 6 | 7 | 0 | 1);
            assert!(near(x) && near(y), "({x},{y})");
        }
        let shifted = checker(64, 48, 3, 2); // content moves by (-3, -2)
                                             // A corner away from the border, so that the shifted patch stays inside the image.
        let &(x, y) = c.iter().find(|&&(x, y)| (16..48).contains(&x) && (16..32).contains(&y)).unwrap();
        let d = descriptor(&g, x, y).unwrap();
        let (x2, y2, s) = search(&shifted, &d, x, y, 4).unwrap();
        assert!(s > 0.999);
        assert_eq!((x2 + 3, y2 + 2), (x, y));
        assert!((ncc(&d, &d) - 1.0).abs() < 1e-5);
    }
}
