// Shared by the forward and backward kernels: the f32 path's per-pixel ray-splat evaluation
// (`fast::lanes`) in WGSL. Constants in braces are filled in from the Rust ones at build time.

const LANES: u32 = 16u;
const CH: u32 = 10u;
const REC: u32 = 24u;
const ALPHA_MIN: f32 = {ALPHA_MIN};
const T_MIN: f32 = {T_MIN};
const DIST_K: f32 = {DIST_K};
const DIST_NEAR: f32 = {DIST_NEAR};
const NEAR: f32 = {NEAR};

// params: width, height, tiles per row, tiles, absgrad, background r g b (f32 bits).
@group(0) @binding(0) var<storage, read> params: array<u32>;
// One record of REC words per visible splat (`Splat32`: t0' t1' t2 c alpha0 colour normal
// share, then rows and columns of its box as u32 bits).
@group(0) @binding(1) var<storage, read> splats: array<f32>;
// Per tile [start, end) into `pairs`; `pairs` the visible-splat index of each pair, front to back.
@group(0) @binding(2) var<storage, read> ranges: array<u32>;
@group(0) @binding(3) var<storage, read> pairs: array<u32>;

fn v3(s: u32, o: u32) -> vec3<f32> {
    return vec3<f32>(splats[s * REC + o], splats[s * REC + o + 1u], splats[s * REC + o + 2u]);
}

fn word(s: u32, o: u32) -> u32 {
    return bitcast<u32>(splats[s * REC + o]);
}

// e^x for x <= 0 as `lanes::exp_neg` (degree-6 Taylor after reduction by ln 2; 0 below -30).
fn exp_neg(x_in: f32) -> f32 {
    let far = x_in < -30.0;
    let x = max(x_in, -30.0);
    let n = floor(fma(x, 1.442695, 0.5));
    let r = fma(-n, 1.4286068e-6, fma(-n, 0.69314575, x));
    var p = fma(r, 1.0 / 720.0, 1.0 / 120.0);
    p = fma(p, r, 1.0 / 24.0);
    p = fma(p, r, 1.0 / 6.0);
    p = fma(p, r, 0.5);
    p = fma(p, r, 1.0);
    p = fma(p, r, 1.0);
    let e = p * bitcast<f32>(u32(i32(n) + 127) << 23u);
    return select(e, 0.0, far);
}

struct Hit {
    alpha: f32,
    g: f32,
    live: bool,
    use3d: bool,
    u: f32,
    v: f32,
    z: f32,
    q: vec3<f32>,
    hu: vec3<f32>,
}

fn hit(s: u32, dx: f32, dy: f32, hv: vec3<f32>) -> Hit {
    let t0 = v3(s, 0u);
    let t2 = v3(s, 6u);
    let hu = vec3<f32>(dx * t2.x - t0.x, dx * t2.y - t0.y, dx * t2.z - t0.z);
    let q = vec3<f32>(hu.y * hv.z - hu.z * hv.y, hu.z * hv.x - hu.x * hv.z, hu.x * hv.y - hu.y * hv.x);
    let ok3 = abs(q.z) > 1e-12;
    let inv = 1.0 / select(1.0, q.z, ok3);
    let u = q.x * inv;
    let v = q.y * inv;
    let z3 = t2.x * u + t2.y * v + t2.z;
    var rho3d = 3.0e38;
    if ok3 && z3 > NEAR {
        rho3d = u * u + v * v;
    }
    let rho2d = 2.0 * (dx * dx + dy * dy);
    let use3d = rho3d <= rho2d;
    let rho = select(rho2d, rho3d, use3d);
    let g = exp_neg(-0.5 * rho);
    let a = splats[s * REC + 11u] * g;
    let z = select(t2.z, z3, use3d);
    return Hit(min(a, 0.99), g, a < 0.99, use3d, u, v, z, q, hu);
}

struct PixelHit {
    dx: f32,
    dy: f32,
    hv: vec3<f32>,
    h: Hit,
}

// Pixel (lane l, row rr) of the tile whose first pixel centre is (fx, fy) against splat s,
// as both kernels must compute it to take the same threshold decisions (and as the CPU
// kernels do: dx = (x0 - c.x) + l, dy = (y0 + rr) - c.y, hv = dy t2 - t1').
fn pixel_hit(s: u32, fx: f32, fy: f32, l: u32, rr: u32) -> PixelHit {
    let dx = (fx - splats[s * REC + 9u]) + f32(l);
    let dy = fy + f32(rr) - splats[s * REC + 10u];
    let t1 = v3(s, 3u);
    let t2 = v3(s, 6u);
    let hv = vec3<f32>(dy * t2.x - t1.x, dy * t2.y - t1.y, dy * t2.z - t1.z);
    return PixelHit(dx, dy, hv, hit(s, dx, dy, hv));
}

// The part [a, b) of a box's range [lo, hi) inside [o, o + n), relative to o (`lanes::clip_span`).
fn clip_span(lo: u32, hi: u32, o: u32, n: u32) -> vec2<u32> {
    let a = max(lo, o) - o;
    let b = max(min(hi, o + n), o) - o;
    return vec2<u32>(a, max(a, b));
}

// Whether splat s's pass covers pixel (row rr, lane l) of the tile at (ox, oy) with `cols` x
// `rows` valid pixels: its box's rows, and the lanes of the pass `forward::pass` picks (a half
// row when the box's columns fit one, else the whole row).
fn covers(s: u32, ox: u32, oy: u32, cols: u32, rows: u32, rr: u32, l: u32) -> bool {
    let rs = clip_span(word(s, 19u), word(s, 20u), oy, rows);
    if rr < rs.x || rr >= rs.y {
        return false;
    }
    let cs = clip_span(word(s, 21u), word(s, 22u), ox, cols);
    if cs.x >= cs.y {
        return false;
    }
    if cs.y <= LANES / 2u {
        return l < LANES / 2u;
    }
    if cs.x >= LANES / 2u {
        return l >= LANES / 2u;
    }
    return true;
}

// What a contribution adds per unit weight to each channel at depth z (`lanes::channels`).
fn channels(s: u32, z: f32) -> array<f32, 10> {
    let iz = 1.0 / z;
    let m = DIST_K * (1.0 - DIST_NEAR * iz);
    let c = v3(s, 12u);
    let n = v3(s, 15u);
    return array<f32, 10>(c.x, c.y, c.z, 1.0, z, n.x, n.y, n.z, m, m * m);
}

fn dist_dm(z: f32) -> f32 {
    let iz = 1.0 / z;
    return DIST_K * DIST_NEAR * iz * iz;
}

struct Tile {
    ox: u32,
    oy: u32,
    cols: u32,
    rows: u32,
}

fn tile(ti: u32) -> Tile {
    let w = params[0];
    let h = params[1];
    let tw = params[2];
    let ox = (ti % tw) * LANES;
    let oy = (ti / tw) * LANES;
    return Tile(ox, oy, min(LANES, w - ox), min(LANES, h - oy));
}
