//! The f32 backward kernel of one tile: splats back to front, each over the rows its box
//! covers, 16 pixels in lanes; each pixel recovers its transmittance by division and keeps
//! the suffix sums of what lies behind (2DGS's backward order). A splat's gradient is summed
//! over the tile's lanes in a fixed order and written to its slot of the sorted pair list,
//! so the result never depends on which thread ran which tile.

use super::forward::{pass, Pass, TileRect, TileState};
use super::lanes::{
    channels, constant_channels, cross, hit, multiversion, prefetch, row_span, Hits, RowHit, Rows, ALPHA_MIN, LANES, PREFETCH_AHEAD,
};
use super::pack::Splat32;
use crate::raster::CH;

/// Per-pair gradient of the projected quantities (in the shifted frame of `Splat32`):
/// colour (3), normal (3), alpha0, t0' (3), t1' (3), t2 (3), c2d (2), and the AbsGS sums
/// (`ProjGrad::centre_abs`, 2; zero unless `Settings::absgrad`).
pub const G: usize = 20;
pub type PairGrad = [f32; G];

/// Per-pixel loss gradients of one tile: dL/d(accumulated channel), dL/d(median depth), and
/// whether the pixel has any.
pub struct TileGrad {
    pub gc: [Rows; CH],
    pub gmed: Rows,
    pub live: Rows,
}

impl TileGrad {
    pub const ZERO: TileGrad = TileGrad { gc: [[[0.0; LANES]; LANES]; CH], gmed: [[0.0; LANES]; LANES], live: [[0.0; LANES]; LANES] };

    pub fn new() -> Box<TileGrad> {
        Box::new(TileGrad::ZERO)
    }
}

#[inline(always)]
fn backward_body<const ABS: bool>(
    splats: &[Splat32],
    list: &[u32],
    rect: TileRect,
    st: &TileState,
    gr: &TileGrad,
    bg: [f32; 3],
    out: &mut [PairGrad],
) {
    let mut t = st.t;
    let mut suffix: [Rows; CH] = [[[0.0; LANES]; LANES]; CH];
    for c in 0..3 {
        for (srow, trow) in suffix[c].iter_mut().zip(&t) {
            for l in 0..LANES {
                srow[l] = trow[l] * bg[c];
            }
        }
    }
    let (ox, oy) = (rect.ox as f32 + 0.5, rect.oy as f32 + 0.5);
    // Per row, one past the last list position any of its live pixels composited: a splat
    // at or beyond it contributes to no pixel of the row.
    let mut row_end = [0u32; LANES];
    for r in 0..rect.rows {
        row_end[r] = (0..LANES).map(|l| if gr.live[r][l] > 0.0 { st.last[r][l] } else { 0 }).max().unwrap_or(0);
    }
    let one = std::hint::black_box(1.0f32);
    for k in (0..list.len()).rev() {
        prefetch(splats, k.checked_sub(PREFETCH_AHEAD).and_then(|j| list.get(j)));
        let s = &splats[list[k] as usize];
        let (r0, r1) = row_span(s, rect.oy, rect.rows);
        let kk = k as u32;
        let mut acc = [[0.0f32; LANES]; G];
        let base = ox - s.c[0];
        let p = pass(s, rect.ox, rect.cols);
        let mut touched = false;
        for r in r0..r1 {
            if kk >= row_end[r] || p == Pass::Skip {
                continue;
            }
            touched = true;
            let dy = oy + r as f32 - s.c[1];
            let rh = RowHit::new(s, dy);
            let mut row = BackRow {
                t: &mut t[r],
                suffix: suffix.each_mut().map(|a| &mut a[r]),
                gc: gr.gc.each_ref().map(|a| &a[r]),
                live: &gr.live[r],
                last: &st.last[r],
                med_idx: &st.med_idx[r],
                gmed: &gr.gmed[r],
            };
            match p {
                Pass::Skip => {}
                Pass::Half(off) => accumulate::<{ LANES / 2 }, ABS>(s, kk, base, off, &rh, &mut row, &mut acc, one),
                Pass::Row => accumulate::<LANES, ABS>(s, kk, base, 0, &rh, &mut row, &mut acc, one),
            }
        }
        out[k] = if touched { lane_sums(&acc) } else { [0.0; G] };
    }
}

/// Each slot's 16 lanes summed by a fixed halving tree (8 + 8, 4 + 4, 2 + 2, 1 + 1): in
/// vector adds rather than 16 dependent scalar ones per slot, and in the same order always.
#[inline(always)]
fn lane_sums(acc: &[[f32; LANES]; G]) -> PairGrad {
    let mut v = *acc;
    let mut half = LANES / 2;
    while half > 0 {
        for row in v.iter_mut() {
            for i in 0..half {
                row[i] += row[i + half];
            }
        }
        half /= 2;
    }
    v.map(|row| row[0])
}

/// One tile row's state in the backward walk.
struct BackRow<'a> {
    t: &'a mut [f32; LANES],
    suffix: [&'a mut [f32; LANES]; CH],
    gc: [&'a [f32; LANES]; CH],
    live: &'a [f32; LANES],
    last: &'a [u32; LANES],
    med_idx: &'a [u32; LANES],
    gmed: &'a [f32; LANES],
}

/// Splat `s`'s gradient terms at lanes [off, off + N) of a row, added to `acc`'s lanes.
#[inline(always)]
fn accumulate<const N: usize, const ABS: bool>(
    s: &Splat32,
    kk: u32,
    base: f32,
    off: usize,
    rh: &RowHit,
    row: &mut BackRow,
    acc: &mut [[f32; LANES]; G],
    one: f32,
) {
    // The lanes' hits first; the rest only for the lanes where this splat was composited.
    let mut hits = Hits::<N>::default();
    let mut ok = [false; N];
    for i in 0..N {
        let l = off + i;
        let h = hit(s, base + l as f32, rh);
        hits.set(i, &h);
        ok[i] = (row.live[l] > 0.0) & (kk < row.last[l]) & (h.alpha >= ALPHA_MIN);
    }
    let any = |lanes: &[bool]| lanes.iter().fold(false, |a, &b| a | b);
    // A whole row whose composited lanes all lie in one half runs the gradient terms on that
    // half only: a lane where the splat was not composited adds zeros and leaves its state as
    // it was, so skipping it changes no bit. (An ellipse's top and bottom rows are narrower
    // than its box, and saturated pixels drop out.)
    let (lo, hi) = (any(&ok[..N / 2]), any(&ok[N / 2..]));
    match (lo, hi) {
        (false, false) => {}
        (true, false) if N == LANES => terms::<{ LANES / 2 }, N, ABS>(s, kk, base, off, 0, rh, row, acc, one, &hits),
        (false, true) if N == LANES => terms::<{ LANES / 2 }, N, ABS>(s, kk, base, off, N / 2, rh, row, acc, one, &hits),
        _ => terms::<N, N, ABS>(s, kk, base, off, 0, rh, row, acc, one, &hits),
    }
}

/// The gradient terms of lanes [off + h0, off + h0 + M) of a row, from their hits
/// (`hits` holds lanes [off, off + N)).
#[inline(always)]
fn terms<const M: usize, const N: usize, const ABS: bool>(
    s: &Splat32,
    kk: u32,
    base: f32,
    off: usize,
    h0: usize,
    rh: &RowHit,
    row: &mut BackRow,
    acc: &mut [[f32; LANES]; G],
    one: f32,
    hits: &Hits<N>,
) {
    let f_const = constant_channels(s);
    for i in h0..h0 + M {
        let l = off + i;
        let dx = base + l as f32;
        let h = hits.get(i);
        let (dy, hv) = (rh.dy, rh.hv);
        let hu = [dx * s.t2[0] - s.t0[0], dx * s.t2[1] - s.t0[1], dx * s.t2[2] - s.t0[2]];
        // `&`, not `&&`, and an opaque 1 in the transmittance update: as in
        // `forward::composite`, either would turn the full stores below into masked ones.
        let ok = (row.live[l] > 0.0) & (kk < row.last[l]) & (h.alpha >= ALPHA_MIN);
        // One division for the transmittance and the ten suffix terms.
        let inv_one_m = 1.0 / (1.0 - h.alpha);
        let tb = row.t[l] * inv_one_m;
        let w = h.alpha * tb;
        // Sums take their terms zeroed rather than selected (see `forward::composite`: a
        // selected sum is a masked load and store on AVX2). Every term is finite in every lane
        // (the intersection's inputs are zeroed below where it does not count), so
        // x + 0 * y = x and the results are bit-identical.
        let okf = ok as u32 as f32;
        let wk = w * okf;
        let (f, dm) = channels(&f_const, h.z);
        let m = f[8];
        let mut dalpha = 0.0f32;
        for c in 0..CH {
            dalpha += row.gc[c][l] * (tb * f[c] - row.suffix[c][l] * inv_one_m);
            row.suffix[c][l] += wk * f[c];
        }
        for c in 0..3 {
            acc[c][l] += wk * row.gc[c][l];
            acc[3 + c][l] += wk * row.gc[5 + c][l];
        }
        let gc = |c: usize| row.gc[c][l];
        let mut dz = w * (gc(4) + gc(8) * dm + gc(9) * 2.0 * m * dm);
        dz += if row.med_idx[l] == kk { row.gmed[l] } else { 0.0 };
        let drho = if h.live { -0.5 * h.alpha * dalpha } else { 0.0 };
        acc[6][l] += if h.live { dalpha * h.g } else { 0.0 } * okf;
        // Through the ray-splat intersection (u, v) = (q0, q1) / q2, q = hu x hv.
        let ok3 = ok & h.use3d;
        // Where no intersection counts, its inputs can be huge or infinite (lanes far from a
        // degenerate splat); zeroed there (selects in registers), the terms below are finite
        // zeros in those lanes and the sums can take them without a select.
        let keep = |x: f32| if ok3 { x } else { 0.0 };
        let (u, v, dz3) = (keep(h.u), keep(h.v), keep(dz));
        let (q, hu, hv3) = (h.q.map(keep), hu.map(keep), hv.map(keep));
        let ok3f = ok3 as u32 as f32;
        let du = keep(2.0 * h.u * drho + dz * s.t2[0]);
        let dv = keep(2.0 * h.v * drho + dz * s.t2[1]);
        let inv = 1.0 / if ok3 { h.q[2] } else { 1.0 };
        let dq = [du * inv, dv * inv, -(du * q[0] + dv * q[1]) * inv * inv];
        let (dhu, dhv) = (cross(hv3, dq), cross(dq, hu));
        let direct = [dz3 * u, dz3 * v, dz3];
        for c in 0..3 {
            acc[7 + c][l] += -dhu[c] * ok3f;
            acc[10 + c][l] += -dhv[c] * ok3f;
            acc[13 + c][l] += (direct[c] + dx * dhu[c] + dy * dhv[c]) * ok3f;
        }
        // Through the low-pass disc rho = 2 |x - c|^2 at depth t22 (slot 15: t2's third).
        let ok2 = ok & !h.use3d;
        let ok2f = ok2 as u32 as f32;
        let dc = [-4.0 * drho * dx, -4.0 * drho * dy];
        acc[15][l] += dz * ok2f;
        acc[16][l] += dc[0] * ok2f;
        acc[17][l] += dc[1] * ok2f;
        // The pixel's own part of the centre gradient, in absolute value.
        if ABS {
            // ok3 and ok2 exclude each other, so one term is a zero. Written as |x| times the
            // condition (every term is finite here): as an if-else chain or selects the loop
            // stayed scalar on AVX2.
            let pick = |c: bool, x: f32| x.abs() * c as u32 as f32;
            acc[18][l] += pick(ok3, dhu[2]) + pick(ok2, s.share * dc[0]);
            acc[19][l] += pick(ok3, dhv[2]) + pick(ok2, s.share * dc[1]);
        }
        // t / (1 - alpha) where the splat counts, t otherwise: a product, not a selected store.
        row.t[l] *= if ok { inv_one_m } else { one };
    }
}

// The AbsGS sums as a compile-time variant: without them the kernel keeps two accumulators
// and their selects per pixel fewer.
multiversion!(pub fn backward_tile(splats: &[Splat32], list: &[u32], rect: TileRect, st: &TileState, gr: &TileGrad, bg: [f32; 3], out: &mut [PairGrad]) = backward_body::<false>);
multiversion!(pub fn backward_tile_abs(splats: &[Splat32], list: &[u32], rect: TileRect, st: &TileState, gr: &TileGrad, bg: [f32; 3], out: &mut [PairGrad]) = backward_body::<true>);
