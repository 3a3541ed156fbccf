// Shared by the projection and its backward: a splat of the packed model in the view's
// camera frame. M = [R_wc t_u, R_wc t_v, R_wc mean + t_wc] by rows (T = K M).

@group(0) @binding(1) var<storage, read> model: array<f32>;

fn m(i: u32, k: u32) -> f32 {
    return model[i * STRIDE + k];
}

// Conic entries (00, 11, 02, 12, 22) of rows r0 r1 r2 at cutoff c: sum_k ra_k rb_k dg_k,
// dg = (c^2, c^2, -1).
fn conic(r0: vec3<f32>, r1: vec3<f32>, r2: vec3<f32>, c: f32) -> array<f32, 5> {
    let dg = vec3<f32>(c * c, c * c, -1.0);
    return array<f32, 5>(dot(r0 * r0, dg), dot(r1 * r1, dg), dot(r0 * r2, dg), dot(r1 * r2, dg), dot(r2 * r2, dg));
}

// Squared half-extents in pixels of the ellipse of conic `k` (cutoff c) along x and y:
// C02^2 - C00 C22 over C22^2 and fx^2, by Cauchy-Binet from m0 x m2 (and m1 x m2), which
// keeps the f32 cancellation of far off-axis splats out (C02^2 and C00 C22 are each huge).
fn half_extents(m0: vec3<f32>, m1: vec3<f32>, m2: vec3<f32>, k: array<f32, 5>, c: f32, fx: f32, fy: f32) -> vec2<f32> {
    let x = cross(m0, m2);
    let y = cross(m1, m2);
    let c2 = c * c;
    let d = 1.0 / (k[4] * k[4]);
    return vec2<f32>(fx * fx * c2 * (x.x * x.x + x.y * x.y - c2 * x.z * x.z) * d, fy * fy * c2 * (y.x * y.x + y.y * y.y - c2 * y.z * y.z) * d);
}

fn view_rotation() -> mat3x3<f32> {
    return mat3x3<f32>(pf(12u), pf(15u), pf(18u), pf(13u), pf(16u), pf(19u), pf(14u), pf(17u), pf(20u));
}

struct Frame {
    mean: vec3<f32>,
    pc: vec3<f32>,
    // Unit quaternion (w, x, y, z) and the norm it had (0: degenerate, identity used).
    q: vec4<f32>,
    qn: f32,
    // Rotation columns: tangents u, v and the normal.
    ru: vec3<f32>,
    rv: vec3<f32>,
    rn: vec3<f32>,
    s: vec2<f32>,
    m0: vec3<f32>,
    m1: vec3<f32>,
    m2: vec3<f32>,
}

fn frame(i: u32) -> Frame {
    let r_wc = view_rotation();
    let t_wc = vec3<f32>(pf(21u), pf(22u), pf(23u));
    let mean = vec3<f32>(m(i, 0u), m(i, 1u), m(i, 2u));
    let pc = r_wc * mean + t_wc;
    var q = vec4<f32>(m(i, 3u), m(i, 4u), m(i, 5u), m(i, 6u));
    var qn = length(q);
    if qn > 1e-12 {
        q = q / qn;
    } else {
        q = vec4<f32>(1.0, 0.0, 0.0, 0.0);
        qn = 0.0;
    }
    let qw = q.x;
    let qx = q.y;
    let qy = q.z;
    let qz = q.w;
    let ru = vec3<f32>(1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy + qw * qz), 2.0 * (qx * qz - qw * qy));
    let rv = vec3<f32>(2.0 * (qx * qy - qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz + qw * qx));
    let rn = vec3<f32>(2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy));
    let s = exp(clamp(vec2<f32>(m(i, 7u), m(i, 8u)), vec2<f32>(-30.0), vec2<f32>(30.0)));
    let mu = r_wc * (ru * s.x);
    let mv = r_wc * (rv * s.y);
    return Frame(mean, pc, q, qn, ru, rv, rn, s, vec3<f32>(mu.x, mv.x, pc.x), vec3<f32>(mu.y, mv.y, pc.y), vec3<f32>(mu.z, mv.z, pc.z));
}
