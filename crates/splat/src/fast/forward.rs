//! The f32 forward kernel of one tile: splats front to back, each over the rows of the tile
//! its box covers, the 16 pixels of a row in SIMD lanes; the tile stops once every pixel has
//! saturated. Per pixel it keeps what the backward needs (`TileState`).

use super::lanes::{dist_m, hit, multiversion, row_span, Rows, ALPHA_MIN, LANES, T_MIN};
use super::pack::Splat32;
use crate::raster::CH;

/// Per-pixel state of one tile after the forward pass (row-major, 16 x 16; pixels beyond
/// the image edge stay at their initial values).
#[derive(Clone)]
pub struct TileState {
    /// r g b, W, sum w z, sum w n (3), sum w m, sum w m^2.
    pub acc: [Rows; CH],
    /// Final transmittance.
    pub t: Rows,
    /// One past the list position of the last contributor.
    pub last: [[u32; LANES]; LANES],
    /// List position of the median-depth contributor (u32::MAX: none).
    pub med_idx: [[u32; LANES]; LANES],
    pub med: Rows,
}

impl TileState {
    pub fn new() -> Box<TileState> {
        Box::new(TileState { acc: [[[0.0; LANES]; LANES]; CH], t: [[1.0; LANES]; LANES], last: [[0; LANES]; LANES], med_idx: [[u32::MAX; LANES]; LANES], med: [[0.0; LANES]; LANES] })
    }
}

/// A tile's place in the image: pixel origin and the number of valid columns and rows.
#[derive(Clone, Copy, Debug)]
pub struct TileRect {
    pub ox: usize,
    pub oy: usize,
    pub cols: usize,
    pub rows: usize,
}

#[inline(always)]
fn forward_body(splats: &[Splat32], list: &[u32], rect: TileRect, st: &mut TileState) {
    let mut active: Rows = [[0.0; LANES]; LANES];
    for row in active.iter_mut().take(rect.rows) {
        row[..rect.cols].fill(1.0);
    }
    // Live pixels per row: a row whose pixels have all saturated is skipped.
    let mut row_live = [0u32; LANES];
    row_live[..rect.rows].fill(rect.cols as u32);
    let mut remaining = (rect.rows * rect.cols) as u32;
    let (ox, oy) = (rect.ox as f32 + 0.5, rect.oy as f32 + 0.5);
    for (k, &si) in list.iter().enumerate() {
        let s = &splats[si as usize];
        let (r0, r1) = row_span(s, rect.oy, rect.rows);
        let kk = k as u32;
        let f_const = [s.color[0], s.color[1], s.color[2], 1.0, 0.0, s.normal[0], s.normal[1], s.normal[2]];
        for r in r0..r1 {
            if row_live[r] == 0 {
                continue;
            }
            let dy = oy + r as f32 - s.c[1];
            let hv = [dy * s.t2[0] - s.t1[0], dy * s.t2[1] - s.t1[1], dy * s.t2[2] - s.t1[2]];
            let mut ended = 0u32;
            let (active, t_row, med, med_idx, last) = (&mut active[r], &mut st.t[r], &mut st.med[r], &mut st.med_idx[r], &mut st.last[r]);
            let acc: [&mut [f32; LANES]; CH] = st.acc.each_mut().map(|a| &mut a[r]);
            for l in 0..LANES {
                let dx = ox + l as f32 - s.c[0];
                let h = hit(s, dx, dy, hv);
                let t = t_row[l];
                let ok = active[l] > 0.0 && h.alpha >= ALPHA_MIN;
                let test_t = t * (1.0 - h.alpha);
                let end = ok && test_t < T_MIN;
                let contrib = ok && !end;
                ended += end as u32;
                active[l] = if end { 0.0 } else { active[l] };
                let w = h.alpha * t;
                let (m, _) = dist_m(h.z);
                let mut f = [0.0f32; CH];
                f[..8].copy_from_slice(&f_const);
                f[4] = h.z;
                f[8] = m;
                f[9] = m * m;
                for c in 0..CH {
                    acc[c][l] += if contrib { w * f[c] } else { 0.0 };
                }
                let median = contrib && t > 0.5;
                med[l] = if median { h.z } else { med[l] };
                med_idx[l] = if median { kk } else { med_idx[l] };
                last[l] = if contrib { kk + 1 } else { last[l] };
                t_row[l] = if contrib { test_t } else { t };
            }
            row_live[r] -= ended;
            remaining -= ended;
        }
        if remaining == 0 {
            break;
        }
    }
}

multiversion!(pub fn forward_tile(splats: &[Splat32], list: &[u32], rect: TileRect, st: &mut TileState) = forward_body);
