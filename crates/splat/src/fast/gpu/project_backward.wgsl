// Backward of `project.wgsl` per splat (`project::project_backward` in the camera-space
// form): from its record's gradient (`reduce.wgsl`: colour, normal, alpha0, the shifted rows
// t0' t1' t2 with the shift held fixed, the low-pass centre, the AbsGS sums) to the packed
// model's layout, and the density statistics of the view (3DGS's viewspace gradient norm in
// NDC units, the visible count, the largest screen radius), added into `stats`.
// params word 5: absgrad.

@group(0) @binding(2) var<storage, read> aux: array<f32>;
@group(0) @binding(3) var<storage, read> sgrad: array<f32>;
@group(0) @binding(4) var<storage, read_write> pgrad: array<f32>;
@group(0) @binding(5) var<storage, read_write> stats: array<f32>;

const G: u32 = 20u;
const SG: u32 = 21u;

fn sg(i: u32, j: u32) -> f32 {
    return sgrad[i * SG + j];
}

fn sg3(i: u32, j: u32) -> vec3<f32> {
    return vec3<f32>(sg(i, j), sg(i, j + 1u), sg(i, j + 2u));
}

// d(sum dR . R(q)) / dq for a unit quaternion (`project::rotation_backward`); dr by columns.
fn rotation_backward(q: vec4<f32>, c0: vec3<f32>, c1: vec3<f32>, c2: vec3<f32>) -> vec4<f32> {
    let w = q.x;
    let x = q.y;
    let y = q.z;
    let z = q.w;
    // Each derivative matrix by columns, dotted with dR's columns.
    let gw = dot(vec3<f32>(0.0, 2.0 * z, -2.0 * y), c0) + dot(vec3<f32>(-2.0 * z, 0.0, 2.0 * x), c1) + dot(vec3<f32>(2.0 * y, -2.0 * x, 0.0), c2);
    let gx = dot(vec3<f32>(0.0, 2.0 * y, 2.0 * z), c0) + dot(vec3<f32>(2.0 * y, -4.0 * x, 2.0 * w), c1) + dot(vec3<f32>(2.0 * z, -2.0 * w, -4.0 * x), c2);
    let gy = dot(vec3<f32>(-4.0 * y, 2.0 * x, -2.0 * w), c0) + dot(vec3<f32>(2.0 * x, 0.0, 2.0 * z), c1) + dot(vec3<f32>(2.0 * w, 2.0 * z, -4.0 * y), c2);
    let gz = dot(vec3<f32>(-4.0 * z, 2.0 * w, 2.0 * x), c0) + dot(vec3<f32>(-2.0 * w, -4.0 * z, 2.0 * y), c1) + dot(vec3<f32>(2.0 * x, 2.0 * y, 0.0), c2);
    return vec4<f32>(gw, gx, gy, gz);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let i = gid.x + gid.y * nw.x * 64u;
    if i >= params[0] {
        return;
    }
    for (var k = 0u; k < STRIDE; k++) {
        pgrad[i * STRIDE + k] = 0.0;
    }
    let flip = aux[i * AUX + 2u];
    if flip == 0.0 {
        return;
    }
    // Visible in this view (3DGS `denom`), whether or not a tile drew it.
    stats[3u * i + 1u] += 1.0;
    stats[3u * i + 2u] = max(stats[3u * i + 2u], aux[i * AUX + 1u]);
    if sg(i, G) == 0.0 {
        return;
    }
    let w = params[1];
    let h = params[2];
    let fx = pf(8u);
    let fy = pf(9u);
    let centre = vec3<f32>(pf(24u), pf(25u), pf(26u));
    let fr = frame(i);
    let m0 = fr.m0;
    let m1 = fr.m1;
    let m2 = fr.m2;
    let cf = conic(m0, m1, m2, 1.0);
    let inv22 = 1.0 / cf[4];
    let q02 = cf[2] * inv22;
    let q12 = cf[3] * inv22;
    // The record's rows t0' = fx m0 + (cx - c0x) m2, t1' likewise, t2 = m2, with the shift c0
    // held fixed; the low-pass centre c = (cx + fx q02, cy + fy q12).
    let g0 = sg3(i, 7u);
    let g1 = sg3(i, 10u);
    var dm0 = fx * g0;
    var dm1 = fy * g1;
    var dm2 = sg3(i, 13u) - fx * q02 * g0 - fy * q12 * g1;
    let dq02 = fx * sg(i, 16u);
    let dq12 = fy * sg(i, 17u);
    let dg = vec3<f32>(1.0, 1.0, -1.0);
    dm0 += dq02 * (m2 * dg) * inv22;
    dm1 += dq12 * (m2 * dg) * inv22;
    dm2 += (dq02 * (m0 * dg - 2.0 * q02 * (m2 * dg)) + dq12 * (m1 * dg - 2.0 * q12 * (m2 * dg))) * inv22;
    // Densification: dL/d(screen centre) at fixed depth is dL/dT02 T22 = dm0.z / fx * z.
    var m2d = vec2<f32>(dm0.z / fx * m2.z, dm1.z / fy * m2.z);
    if params[5] != 0u {
        m2d = vec2<f32>(sg(i, 18u), sg(i, 19u)) * abs(m2.z);
    }
    stats[3u * i] += length(m2d * vec2<f32>(0.5 * f32(w), 0.5 * f32(h)));
    // M's columns: R_wc t_u, R_wc t_v, R_wc mean + t_wc.
    let rt = transpose(view_rotation());
    let dtu = rt * vec3<f32>(dm0.x, dm1.x, dm2.x);
    let dtv = rt * vec3<f32>(dm0.y, dm1.y, dm2.y);
    var dmean = rt * vec3<f32>(dm0.z, dm1.z, dm2.z);
    let o = i * STRIDE;
    if abs(m(i, 7u)) < 30.0 {
        pgrad[o + 7u] = fr.s.x * dot(fr.ru, dtu);
    }
    if abs(m(i, 8u)) < 30.0 {
        pgrad[o + 8u] = fr.s.y * dot(fr.rv, dtv);
    }
    if fr.qn > 0.0 {
        let dq = rotation_backward(fr.q, fr.s.x * dtu, fr.s.y * dtv, flip * sg3(i, 3u));
        let qd = dot(fr.q, dq);
        let gq = (dq - fr.q * qd) / fr.qn;
        pgrad[o + 3u] = gq.x;
        pgrad[o + 4u] = gq.y;
        pgrad[o + 5u] = gq.z;
        pgrad[o + 6u] = gq.w;
    }
    let op = m(i, 9u);
    if abs(op) < 60.0 {
        let a0 = 1.0 / (1.0 + exp(-op));
        pgrad[o + 9u] = sg(i, 6u) * a0 * (1.0 - a0);
    }
    // Colour through SH and the view direction (clamped channels pass nothing).
    let dv = fr.mean - centre;
    let dl = max(length(dv), 1e-12);
    let dir = dv / dl;
    let degree = params[4];
    let b = sh_basis(dir, degree);
    let gb = sh_grad(dir, degree);
    let nc = (degree + 1u) * (degree + 1u);
    let clamped = bitcast<u32>(aux[i * AUX + 3u]);
    var ddir = vec3<f32>(0.0);
    for (var ch = 0u; ch < 3u; ch++) {
        if (clamped & (1u << ch)) != 0u {
            continue;
        }
        let dc = sg(i, ch);
        for (var k = 0u; k < nc; k++) {
            pgrad[o + 10u + 3u * k + ch] = b[k] * dc;
            ddir += m(i, 10u + 3u * k + ch) * dc * gb[k];
        }
    }
    dmean += (ddir - dir * dot(dir, ddir)) / dl;
    pgrad[o] = dmean.x;
    pgrad[o + 1u] = dmean.y;
    pgrad[o + 2u] = dmean.z;
}
