//! Per-view set-up of the f32 path: each visible splat's projection (computed once per view
//! in f64 by `project::project`) packed into one f32 record. The kernels' lanes are pixels and
//! a record is broadcast to all of them, so one contiguous record per splat (two cache lines)
//! serves a tile better than a column per field would (22 scattered loads per splat).

use crate::project::Proj;

/// A visible splat in the kernels' terms. T's first two rows are shifted to the splat's screen
/// centre c (t0' = t0 - c.x t2, t1' = t1 - c.y t2) so that the per-pixel products work on
/// small numbers: in f32, x t2 - t0 at x ~ 500 px cancels away most of the digits.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(32))]
pub struct Splat32 {
    pub t0: [f32; 3],
    pub t1: [f32; 3],
    pub t2: [f32; 3],
    /// Screen centre: the low-pass filter centre (`Proj::c2d`) and the shift of t0, t1.
    pub c: [f32; 2],
    pub alpha0: f32,
    pub color: [f32; 3],
    pub normal: [f32; 3],
    /// `Proj::centre_share` (the AbsGS statistic of low-pass pixels).
    pub share: f32,
    /// Pixel rows [y0, y1) and columns [x0, x1) of the splat's box.
    pub rows: [u32; 2],
    pub cols: [u32; 2],
}

impl Splat32 {
    pub fn new(p: &Proj) -> Splat32 {
        let c = [p.c2d[0] as f32, p.c2d[1] as f32];
        let (cx, cy) = (c[0] as f64, c[1] as f64);
        let f = |v: [f64; 3]| [v[0] as f32, v[1] as f32, v[2] as f32];
        let t = &p.t;
        Splat32 {
            t0: f([t[0][0] - cx * t[2][0], t[0][1] - cx * t[2][1], t[0][2] - cx * t[2][2]]),
            t1: f([t[1][0] - cy * t[2][0], t[1][1] - cy * t[2][1], t[1][2] - cy * t[2][2]]),
            t2: f(t[2]),
            c,
            alpha0: p.alpha0 as f32,
            color: f(p.color),
            normal: f(p.normal),
            share: p.centre_share as f32,
            rows: [p.bbox[2] as u32, p.bbox[3] as u32],
            cols: [p.bbox[0] as u32, p.bbox[1] as u32],
        }
    }
}
