//! The f32 forward kernel of one tile: splats front to back, each over the rows of the tile
//! its box covers, the 16 pixels of a row in SIMD lanes; the tile stops once every pixel has
//! saturated. Per pixel it keeps what the backward needs (`TileState`).

use super::lanes::{
    channels, clip_span, constant_channels, hit, multiversion, prefetch, row_span, RowHit, Rows, ALPHA_MIN, LANES, PREFETCH_AHEAD, T_MIN,
};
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
    /// Before any splat: nothing accumulated, full transmittance.
    pub const EMPTY: TileState = TileState {
        acc: [[[0.0; LANES]; LANES]; CH],
        t: [[1.0; LANES]; LANES],
        last: [[0; LANES]; LANES],
        med_idx: [[u32::MAX; LANES]; LANES],
        med: [[0.0; LANES]; LANES],
    };

    pub fn new() -> Box<TileState> {
        Box::new(TileState::EMPTY)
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

/// Lanes [start, start + N) of a tile's per-pixel state (N = 16: a row, 8: half of one).
struct View<'a, const N: usize> {
    active: &'a mut [f32; N],
    t: &'a mut [f32; N],
    med_idx: &'a mut [u32; N],
    last: &'a mut [u32; N],
    acc: [&'a mut [f32; N]; CH],
}

fn lanes_of<const N: usize, T>(rows: &mut [[T; LANES]; LANES], start: usize) -> &mut [T; N] {
    (&mut rows.as_flattened_mut()[start..start + N]).try_into().unwrap()
}

impl<'a, const N: usize> View<'a, N> {
    fn new(active: &'a mut Rows, st: &'a mut TileState, start: usize) -> View<'a, N> {
        View {
            active: lanes_of(active, start),
            t: lanes_of(&mut st.t, start),
            med_idx: lanes_of(&mut st.med_idx, start),
            last: lanes_of(&mut st.last, start),
            acc: st.acc.each_mut().map(|a| lanes_of(a, start)),
        }
    }
}

/// 1 and 0 that the compiler cannot see through (`composite`'s state updates).
#[derive(Clone, Copy)]
struct Opaque {
    one: f32,
    zero: u32,
}

/// Composites splat `s` (list position kk) over the N lanes of `v`, lane i at offset
/// (base + off + i, dy) from the splat's centre; returns how many lanes saturated.
#[inline(always)]
fn composite<const N: usize>(s: &Splat32, kk: u32, base: f32, off: usize, dy: f32, v: &mut View<N>, id: Opaque) -> u32 {
    let f_const = constant_channels(s);
    let rh = RowHit::new(s, dy);
    // First the lanes' alpha and depth, then - only when some active lane reaches the alpha
    // threshold (a fifth of the rows a splat's tiles give it reach none) - the compositing.
    let (mut alpha, mut z) = ([0.0f32; N], [0.0f32; N]);
    let mut any = false;
    for i in 0..N {
        // dx as the backward computes it, so that both take the same threshold decisions.
        let h = hit(s, base + (off + i) as f32, &rh);
        alpha[i] = h.alpha;
        z[i] = h.z;
        any |= (v.active[i] > 0.0) & (h.alpha >= ALPHA_MIN);
    }
    if !any {
        return 0;
    }
    let mut ended = 0u32;
    // The state is updated in local copies, written back once: through the state's own
    // references the compiler cannot rule out that they overlap, and it left the 8-lane
    // (half-row) loop scalar on AVX2.
    let (mut active, mut ts, mut med_idx, mut last) = (*v.active, *v.t, *v.med_idx, *v.last);
    let mut acc: [[f32; N]; CH] = std::array::from_fn(|c| *v.acc[c]);
    for i in 0..N {
        let (a, zi) = (alpha[i], z[i]);
        let t = ts[i];
        // `&` rather than `&&`: a short circuit is a branch in the compiler's view, and the
        // stores after it become masked stores (below).
        let ok = (active[i] > 0.0) & (a >= ALPHA_MIN);
        let test_t = t * (1.0 - a);
        let end = ok & (test_t < T_MIN);
        let contrib = ok & !end;
        ended += end as u32;
        // Per-pixel state is updated by full stores only (products, max): `x = if c { y } else
        // { x }` compiles to a masked store on AVX2, which the next splat's loads of the same
        // pixels wait on, like the masked sums below. The identities (1, 0) come from
        // `Opaque`: with literal ones LLVM folds x * 1 and max(x, 0) and is back at the
        // masked store. active is 0 or 1, so the product is exact.
        active[i] *= if end { 0.0 } else { id.one };
        // The weight is zeroed rather than the sum selected: `acc += if c { x } else { 0 }`
        // compiles to a masked load and store on AVX2, and the next splat's load of the same
        // pixels then waits on that store (no store forwarding from a masked store); on an
        // AMD EPYC those loads held a fifth of the forward. x + 0 * f = x for the finite
        // f here, and no sum is ever -0, so the result is bit-identical.
        let w = if contrib { a * t } else { 0.0 };
        let (f, _) = channels(&f_const, zi);
        for c in 0..CH {
            acc[c][i] += w * f[c];
        }
        // The median-depth contributor is the last with t > 0.5 (its depth is read back at
        // the end of the tile, `median_depths`). List positions only grow, so both indices
        // update by a max: `last` holds one past a position, `med_idx` u32::MAX for none,
        // which the wrapping + 1 maps to 0.
        let median = contrib & (t > 0.5);
        med_idx[i] = med_idx[i].wrapping_add(1).max(if median { kk + 1 } else { id.zero }).wrapping_sub(1);
        last[i] = last[i].max(if contrib { kk + 1 } else { id.zero });
        // test_t = t (1 - a) where the splat counts, t otherwise: a product, not a selected store.
        ts[i] = t * if contrib { 1.0 - a } else { 1.0 };
    }
    (*v.active, *v.t, *v.med_idx, *v.last) = (active, ts, med_idx, last);
    for (to, from) in v.acc.iter_mut().zip(&acc) {
        **to = *from;
    }
    ended
}

/// Which lanes of a tile row a splat's box needs: none, one half (8 lanes, from lane `off`),
/// or the whole row. Small splats fit one half, and half the lanes cost half the work. (A
/// window of 8 lanes at any offset, for small boxes that straddle the halves, measured no
/// faster.)
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Pass {
    Skip,
    Half(usize),
    Row,
}

/// The pass for the columns splat `s`'s box covers in a tile at column `ox` (`cols` valid).
#[inline(always)]
pub fn pass(s: &Splat32, ox: usize, cols: usize) -> Pass {
    let (l0, l1) = clip_span(s.cols, ox, cols);
    if l0 >= l1 {
        Pass::Skip
    } else if l1 <= LANES / 2 {
        Pass::Half(0)
    } else if l0 >= LANES / 2 {
        Pass::Half(LANES / 2)
    } else {
        Pass::Row
    }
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
    let id = Opaque { one: std::hint::black_box(1.0), zero: std::hint::black_box(0) };
    for (k, &si) in list.iter().enumerate() {
        prefetch(splats, list.get(k + PREFETCH_AHEAD));
        let s = &splats[si as usize];
        let (r0, r1) = row_span(s, rect.oy, rect.rows);
        let kk = k as u32;
        let p = pass(s, rect.ox, rect.cols);
        let base = ox - s.c[0];
        for r in r0..r1 {
            if row_live[r] == 0 {
                continue;
            }
            let dy = oy + r as f32 - s.c[1];
            let at = r * LANES;
            let ended = match p {
                Pass::Skip => 0,
                Pass::Half(off) => composite::<{ LANES / 2 }>(s, kk, base, off, dy, &mut View::new(&mut active, st, at + off), id),
                Pass::Row => composite::<LANES>(s, kk, base, 0, dy, &mut View::new(&mut active, st, at), id),
            };
            row_live[r] -= ended;
            remaining -= ended;
        }
        if remaining == 0 {
            break;
        }
    }
    median_depths(splats, list, rect, st);
}

/// Each pixel's median depth: the depth at which its median-depth contributor (`med_idx`) was
/// hit, evaluated again with the same operations as in `composite`, so the same bits.
#[inline(always)]
fn median_depths(splats: &[Splat32], list: &[u32], rect: TileRect, st: &mut TileState) {
    let (ox, oy) = (rect.ox as f32 + 0.5, rect.oy as f32 + 0.5);
    for r in 0..rect.rows {
        for l in 0..rect.cols {
            let k = st.med_idx[r][l];
            if k == u32::MAX {
                continue;
            }
            let s = &splats[list[k as usize] as usize];
            let rh = RowHit::new(s, oy + r as f32 - s.c[1]);
            st.med[r][l] = hit(s, (ox - s.c[0]) + l as f32, &rh).z;
        }
    }
}

multiversion!(pub fn forward_tile(splats: &[Splat32], list: &[u32], rect: TileRect, st: &mut TileState) = forward_body);
