// Shared by the per-view set-up kernels: the packed model's layout, the view's parameters and
// the exact splat-tile test of `cull.rs`, evaluated in pixel coordinates relative to the
// splat's centre c (the record's shifted rows t0', t1') so that f32 keeps its digits.

const TILE: u32 = 16u;
const REC: u32 = 24u;
// Words per splat of the packed model: mean 3, quat 4, log-scale 2, opacity 1, SH 16 x 3.
const STRIDE: u32 = 58u;
const AUX: u32 = 4u;
const GROW: f32 = 1e-3;

// params: n, width, height, tiles per row, SH degree, then as f32 bits from word 8:
// fx fy cx cy, R_wc (row-major, 9), t_wc (3), camera centre (3).
@group(0) @binding(0) var<storage, read> params: array<u32>;

fn pf(i: u32) -> f32 {
    return bitcast<f32>(params[i]);
}

fn quad_at(q: array<f32, 6>, x: f32, y: f32) -> f32 {
    return q[0] * x * x + 2.0 * q[1] * x * y + q[2] * y * y + 2.0 * q[3] * x + 2.0 * q[4] * y + q[5];
}

// Minimum of the quadratic over [x0, x1] x [y0, y1] (`Quad::min_over`).
fn quad_min(q: array<f32, 6>, x0: f32, x1: f32, y0: f32, y1: f32) -> f32 {
    var m = min(min(quad_at(q, x0, y0), quad_at(q, x1, y0)), min(quad_at(q, x0, y1), quad_at(q, x1, y1)));
    if q[2] > 0.0 {
        m = min(m, quad_at(q, x0, clamp(-(q[1] * x0 + q[4]) / q[2], y0, y1)));
        m = min(m, quad_at(q, x1, clamp(-(q[1] * x1 + q[4]) / q[2], y0, y1)));
    }
    if q[0] > 0.0 {
        m = min(m, quad_at(q, clamp(-(q[1] * y0 + q[3]) / q[0], x0, x1), y0));
        m = min(m, quad_at(q, clamp(-(q[1] * y1 + q[3]) / q[0], x0, x1), y1));
    }
    let det = q[0] * q[2] - q[1] * q[1];
    if q[0] > 0.0 && det > 0.0 {
        let x = (q[1] * q[4] - q[2] * q[3]) / det;
        let y = (q[1] * q[3] - q[0] * q[4]) / det;
        if x >= x0 && x <= x1 && y >= y0 && y <= y1 {
            m = min(m, quad_at(q, x, y));
        }
    }
    return m;
}

struct Cover {
    q: array<f32, 6>,
    disc2: f32,
    c: vec2<f32>,
    box_: vec4<u32>,
}

// The splat's conic x^T Q x <= 0 in centre-relative pixels (Q from adj(T')), its low-pass
// disc, its centre and box [x0, x1, y0, y1), from its record and rho_cut.
fn cover(t0: vec3<f32>, t1: vec3<f32>, t2: vec3<f32>, c: vec2<f32>, box_: vec4<u32>, rho_cut: f32) -> Cover {
    let cut2 = rho_cut * (1.0 + GROW) + GROW;
    let a = cross(t1, t2);
    let b = cross(t2, t0);
    let d = cross(t0, t1);
    var q = array<f32, 6>();
    q[0] = qab(a, a, cut2);
    q[1] = qab(a, b, cut2);
    q[2] = qab(b, b, cut2);
    q[3] = qab(a, d, cut2);
    q[4] = qab(b, d, cut2);
    q[5] = qab(d, d, cut2);
    return Cover(q, 0.5 * cut2, c, box_);
}

fn qab(a: vec3<f32>, b: vec3<f32>, cut2: f32) -> f32 {
    return a.x * b.x + a.y * b.y - cut2 * a.z * b.z;
}

// Whether the splat reaches alpha 1/255 at some pixel centre of tile (tx, ty).
fn touches(cv: Cover, tx: u32, ty: u32, w: u32, h: u32) -> bool {
    let x0 = f32(tx * TILE) + 0.5 - cv.c.x;
    let x1 = f32(min((tx + 1u) * TILE, w)) - 0.5 - cv.c.x;
    let y0 = f32(ty * TILE) + 0.5 - cv.c.y;
    let y1 = f32(min((ty + 1u) * TILE, h)) - 0.5 - cv.c.y;
    let ddx = clamp(0.0, x0, x1);
    let ddy = clamp(0.0, y0, y1);
    return ddx * ddx + ddy * ddy <= cv.disc2 || quad_min(cv.q, x0, x1, y0, y1) <= 0.0;
}
