//! What the f32 kernels share: the instruction-set choice made at run time (as the GEMM
//! kernels choose theirs), a branch-free exp the compiler vectorises, and the per-pixel
//! ray-splat evaluation of one tile row. Kernels are written as loops over the 16 pixels of a
//! tile row with selects instead of branches (`&`, not `&&`), and every store to per-pixel
//! state is a full store: sums take zeroed terms rather than selected ones, other state updates
//! are products and maxima (`acc += if c { x } else { 0 }` or `x = if c { y } else { x }`
//! becomes a masked store on AVX2, which stalls the next splat's loads of the same pixels);
//! each is compiled three times (AVX-512, AVX2 +
//! FMA, baseline) and the same operations in the same order run on every level, so the three
//! give bit-identical results (Rust never contracts a * b + c into an FMA on its own, and an
//! explicit `mul_add` is exactly rounded everywhere).

use super::pack::Splat32;

/// Pixels of a tile row: the SIMD lanes of the kernels.
pub const LANES: usize = crate::raster::TILE;
/// Per-pixel values of a tile, by row.
pub type Rows = [[f32; LANES]; LANES];

/// Instruction set of the f32 kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Simd {
    /// 16 f32 lanes per instruction (one tile row).
    Avx512,
    /// 8 f32 lanes.
    Avx2,
    /// Whatever the build target allows without run-time detection.
    Baseline,
}

impl Simd {
    /// The widest level this CPU runs.
    pub fn detect() -> Simd {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512vl")
                && std::is_x86_feature_detected!("avx512dq")
            {
                return Simd::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return Simd::Avx2;
            }
        }
        Simd::Baseline
    }

    /// `self` if this CPU runs it, else the best level it does run.
    pub fn supported(self) -> Simd {
        let best = Simd::detect();
        let rank = |s: Simd| match s {
            Simd::Avx512 => 2,
            Simd::Avx2 => 1,
            Simd::Baseline => 0,
        };
        if rank(self) <= rank(best) {
            self
        } else {
            best
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Simd::Avx512 => "avx512",
            Simd::Avx2 => "avx2",
            Simd::Baseline => "baseline",
        }
    }
}

/// Defines `$name(simd, args..)` that runs `$body(args..)` compiled for the chosen level.
macro_rules! multiversion {
    ($vis:vis fn $name:ident($($arg:ident: $ty:ty),*) = $body:path) => {
        $vis fn $name(simd: $crate::fast::Simd, $($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
                unsafe fn avx512($($arg: $ty),*) { $body($($arg),*) }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($arg: $ty),*) { $body($($arg),*) }
                // Safety: `Simd::supported` only names levels this CPU reports.
                match simd.supported() {
                    $crate::fast::Simd::Avx512 => return unsafe { avx512($($arg),*) },
                    $crate::fast::Simd::Avx2 => return unsafe { avx2($($arg),*) },
                    $crate::fast::Simd::Baseline => {}
                }
            }
            $body($($arg),*)
        }
    };
}
pub(crate) use multiversion;

/// e^x for x <= 0: range reduction by ln 2 and a degree-6 Taylor polynomial on |r| <= ln2 / 2
/// (Horner in fused multiply-adds: exactly rounded on every level, in software on the
/// baseline one, so the levels still agree to the bit), relative error under 2.5e-7
/// (measured 2.2e-7); exactly 0 below -30 (e^-30 ~ 1e-13, far below any alpha that counts).
/// That flush matters for speed: most lanes of a row lie far outside a splat, and
/// e^-87 ~ 1e-38 would make the products that follow subnormal, which costs ~100 cycles per
/// vector operation.
#[inline(always)]
pub fn exp_neg(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    let far = x < -30.0;
    let x = x.max(-30.0);
    let n = x.mul_add(LOG2E, 0.5).floor();
    let r = (-n).mul_add(LN2_LO, (-n).mul_add(LN2_HI, x));
    let mut p = r.mul_add(1.0 / 720.0, 1.0 / 120.0);
    for c in [1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = p.mul_add(r, c);
    }
    // Safety: n is an integer in [-44, 0] (x was clamped), so the conversion is exact; the
    // checked `as` cast would not vectorise (it tests every lane for NaN and range).
    let ni: i32 = unsafe { n.to_int_unchecked() };
    let e = p * f32::from_bits(((ni + 127) as u32) << 23);
    if far {
        0.0
    } else {
        e
    }
}

pub const ALPHA_MIN: f32 = crate::project::ALPHA_MIN as f32;
pub const T_MIN: f32 = crate::raster::T_MIN as f32;
pub const DIST_K: f32 = (crate::raster::DIST_FAR / (crate::raster::DIST_FAR - crate::raster::DIST_NEAR)) as f32;
pub const DIST_NEAR: f32 = crate::raster::DIST_NEAR as f32;

/// The 2DGS NDC-mapped depth m(z) and dm/dz (`raster::dist_m` in f32), with one division
/// (a 16-lane division costs as much as a dozen multiplications).
#[inline(always)]
pub fn dist_m(z: f32) -> (f32, f32) {
    let iz = 1.0 / z;
    (DIST_K * (1.0 - DIST_NEAR * iz), DIST_K * DIST_NEAR * iz * iz)
}

/// The splat's constant channels (colour, 1, -, normal; slot 4 is the depth's), per splat.
#[inline(always)]
pub fn constant_channels(s: &Splat32) -> [f32; 8] {
    [s.color[0], s.color[1], s.color[2], 1.0, 0.0, s.normal[0], s.normal[1], s.normal[2]]
}

/// What a contribution adds to each accumulated channel per unit weight, at depth z:
/// r g b, 1, z, n (3), m(z), m(z)^2 (`raster::CH`); and dm/dz.
#[inline(always)]
pub fn channels(constant: &[f32; 8], z: f32) -> ([f32; crate::raster::CH], f32) {
    let (m, dm) = dist_m(z);
    let mut f = [0.0f32; crate::raster::CH];
    f[..8].copy_from_slice(constant);
    f[4] = z;
    f[8] = m;
    f[9] = m * m;
    (f, dm)
}

/// One pixel against one splat (`raster::hit` in f32, in coordinates relative to the
/// splat's screen centre: dx = x - c.x, hv = dy t2 - t1').
#[derive(Clone, Copy)]
pub struct Hit {
    /// min(0.99, alpha0 exp(-rho / 2)).
    pub alpha: f32,
    /// exp(-rho / 2).
    pub g: f32,
    /// The unclamped alpha was below 0.99 (alpha passes gradient to opacity and rho).
    pub live: bool,
    /// The ray-splat intersection won over the low-pass disc.
    pub use3d: bool,
    pub u: f32,
    pub v: f32,
    pub z: f32,
    pub q: [f32; 3],
}

/// The `Hit`s of N lanes, field by field (an array of `Hit`s, with its bools, does not
/// vectorise: the backward ran 3x slower with one).
pub struct Hits<const N: usize> {
    alpha: [f32; N],
    g: [f32; N],
    live: [bool; N],
    use3d: [bool; N],
    u: [f32; N],
    v: [f32; N],
    z: [f32; N],
    q: [[f32; N]; 3],
}

impl<const N: usize> Default for Hits<N> {
    fn default() -> Self {
        let z = [0.0; N];
        Hits { alpha: z, g: z, live: [false; N], use3d: [false; N], u: z, v: z, z, q: [z; 3] }
    }
}

impl<const N: usize> Hits<N> {
    #[inline(always)]
    pub fn set(&mut self, i: usize, h: &Hit) {
        self.alpha[i] = h.alpha;
        self.g[i] = h.g;
        self.live[i] = h.live;
        self.use3d[i] = h.use3d;
        self.u[i] = h.u;
        self.v[i] = h.v;
        self.z[i] = h.z;
        for c in 0..3 {
            self.q[c][i] = h.q[c];
        }
    }

    #[inline(always)]
    pub fn get(&self, i: usize) -> Hit {
        Hit {
            alpha: self.alpha[i],
            g: self.g[i],
            live: self.live[i],
            use3d: self.use3d[i],
            u: self.u[i],
            v: self.v[i],
            z: self.z[i],
            q: [self.q[0][i], self.q[1][i], self.q[2][i]],
        }
    }
}

/// How many list positions ahead the kernels ask for a splat's record: a tile's list
/// visits splats in depth order, scattered over the view's records (100,000 splats: 9.6 MB),
/// so without a hint each record's load misses the cache (a tenth of both kernels' time on
/// an AMD EPYC); one splat's rows take long enough that a few ahead hide the miss.
pub const PREFETCH_AHEAD: usize = 4;

/// Asks the cache for record `i` (both of its lines). A hint only: results do not change.
#[inline(always)]
pub fn prefetch(splats: &[Splat32], i: Option<&u32>) {
    #[cfg(target_arch = "x86_64")]
    if let Some(s) = i.and_then(|&i| splats.get(i as usize)) {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let p = (s as *const Splat32).cast::<i8>();
        // Safety: SSE is part of x86_64, and a prefetch of any address has no effect beyond
        // the cache; both addresses lie inside the record (96 bytes, 32-aligned).
        unsafe {
            _mm_prefetch::<_MM_HINT_T0>(p);
            _mm_prefetch::<_MM_HINT_T0>(p.add(64));
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (splats, i);
}

/// `project::NEAR` in f32.
pub const NEAR32: f32 = crate::project::NEAR as f32;

/// What a splat's hits share along one tile row (dy fixed): hv = dy t2 - t1' and the two
/// cross products that make q = hu x hv linear in dx. With hu = dx t2 - t0',
/// q = dx (t2 x hv) - t0' x hv: three fused multiply-adds per pixel instead of hu and a cross
/// product (fifteen operations).
#[derive(Clone, Copy)]
pub struct RowHit {
    pub dy: f32,
    pub hv: [f32; 3],
    a: [f32; 3],
    b: [f32; 3],
}

/// x × y: `RowHit`'s and the backward's cross products.
#[inline(always)]
pub fn cross(x: [f32; 3], y: [f32; 3]) -> [f32; 3] {
    [x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]]
}

impl RowHit {
    #[inline(always)]
    pub fn new(s: &Splat32, dy: f32) -> RowHit {
        let hv = [dy * s.t2[0] - s.t1[0], dy * s.t2[1] - s.t1[1], dy * s.t2[2] - s.t1[2]];
        RowHit { dy, hv, a: cross(s.t2, hv), b: cross(s.t0, hv) }
    }
}

#[inline(always)]
pub fn hit(s: &Splat32, dx: f32, row: &RowHit) -> Hit {
    let dy = row.dy;
    let q = [dx.mul_add(row.a[0], -row.b[0]), dx.mul_add(row.a[1], -row.b[1]), dx.mul_add(row.a[2], -row.b[2])];
    let ok3 = q[2].abs() > 1e-12;
    let inv = 1.0 / if ok3 { q[2] } else { 1.0 };
    let (u, v) = (q[0] * inv, q[1] * inv);
    // A ray that meets the splat's plane only behind the near plane has no intersection (the
    // low-pass disc stands in, as when the ray runs parallel to the plane).
    let z3 = s.t2[0] * u + s.t2[1] * v + s.t2[2];
    let rho3d = if ok3 && z3 > NEAR32 { u * u + v * v } else { f32::INFINITY };
    let rho2d = 2.0 * (dx * dx + dy * dy);
    let use3d = rho3d <= rho2d;
    let rho = if use3d { rho3d } else { rho2d };
    let g = exp_neg(-0.5 * rho);
    let a = s.alpha0 * g;
    let z = if use3d { z3 } else { s.t2[2] };
    Hit { alpha: a.min(0.99), g, live: a < 0.99, use3d, u, v, z, q }
}

/// The part [a, b) of a box's pixel range [lo, hi) inside a tile's range [o, o + n), relative
/// to o (empty: a == b).
#[inline(always)]
pub fn clip_span([lo, hi]: [u32; 2], o: usize, n: usize) -> (usize, usize) {
    let a = (lo as usize).max(o) - o;
    let b = (hi as usize).min(o + n).max(o) - o;
    (a, b.max(a))
}

/// Rows [r0, r1) of a tile (rows relative to its origin `oy`, `rows` valid) that splat `s`'s
/// box covers.
#[inline(always)]
pub fn row_span(s: &Splat32, oy: usize, rows: usize) -> (usize, usize) {
    clip_span(s.rows, oy, rows)
}

#[cfg(test)]
mod tests {
    use super::exp_neg;

    #[test]
    fn exp_neg_is_within_its_stated_error_and_flushes_below_minus_30() {
        // Degree-6 Taylor on |r| <= ln2/2 truncates at (ln2/2)^7 / 7! ~ 1.2e-7 relative; the
        // f32 rounding of the Horner steps and of the range reduction adds a few ulp (6e-8
        // each): 2.5e-7 bounds both. Checked against f64 exp on a dense grid of [-30, 0].
        let mut worst = 0.0f64;
        for k in 0..=300_000 {
            let x = -30.0 * k as f32 / 300_000.0;
            let want = (x as f64).exp();
            worst = worst.max((exp_neg(x) as f64 - want).abs() / want);
        }
        assert!(worst < 2.5e-7, "relative error {worst}");
        assert_eq!(exp_neg(0.0), 1.0);
        assert_eq!(exp_neg(-30.5), 0.0);
        assert_eq!(exp_neg(-1e30), 0.0);
    }
}
