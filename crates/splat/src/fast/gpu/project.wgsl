// Per-splat projection of the resident model (`project::project` in f32): the record the tile
// kernels read (`Splat32`), the depth sort key (u32::MAX when not visible), the splat's
// index, how many tiles it touches, and aux (rho_cut, screen radius, normal flip, clamped
// colour channels as bits) for the binning and the backward. The homography is formed in
// camera space and shifted to the splat's centre there, T' = diag(fx, fy, 1) (M - c' m2), so
// that no product carries whole pixel coordinates through f32.

@group(0) @binding(2) var<storage, read_write> rec: array<f32>;
@group(0) @binding(3) var<storage, read_write> keys: array<u32>;
@group(0) @binding(4) var<storage, read_write> vals: array<u32>;
@group(0) @binding(5) var<storage, read_write> counts: array<u32>;
@group(0) @binding(6) var<storage, read_write> aux: array<f32>;

fn hidden(i: u32) {
    keys[i] = 0xffffffffu;
    vals[i] = i;
    counts[i] = 0u;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let i = gid.x + gid.y * nw.x * 64u;
    let n = params[0];
    if i >= n {
        return;
    }
    let w = params[1];
    let h = params[2];
    let fx = pf(8u);
    let fy = pf(9u);
    let centre = vec3<f32>(pf(24u), pf(25u), pf(26u));
    let fr = frame(i);
    let mean = fr.mean;
    let pc = fr.pc;
    if !(pc.z > NEAR) {
        hidden(i);
        return;
    }
    let rn = fr.rn;
    let m0 = fr.m0;
    let m1 = fr.m1;
    let m2 = fr.m2;
    let cf = conic(m0, m1, m2, 1.0);
    if abs(cf[4]) < 1e-12 {
        hidden(i);
        return;
    }
    let q02 = cf[2] / cf[4];
    let q12 = cf[3] / cf[4];
    let c2d = vec2<f32>(pf(10u) + fx * q02, pf(11u) + fy * q12);
    // Finite (NaN fails both comparisons).
    if !(abs(c2d.x) < 3.0e38 && abs(c2d.y) < 3.0e38) {
        hidden(i);
        return;
    }
    var radius = 0.0;
    let c3 = conic(m0, m1, m2, 3.0);
    if abs(c3[4]) >= 1e-12 {
        let he = half_extents(m0, m1, m2, c3, 3.0, fx, fy);
        let hx = he.x;
        let hy = he.y;
        if hx >= 0.0 && hy >= 0.0 && m2.z - 3.0 * length(m2.xy) > 1e-9 {
            radius = sqrt(max(hx, hy));
        }
    }
    let alpha0 = 1.0 / (1.0 + exp(-clamp(m(i, 9u), -60.0, 60.0)));
    if alpha0 < ALPHA_MIN {
        hidden(i);
        return;
    }
    let rho_max = 2.0 * log(alpha0 / ALPHA_MIN);
    let cut = sqrt(rho_max);
    let lp = sqrt(rho_max / 2.0);
    var bx = vec4<f32>(c2d.x - lp, c2d.x + lp, c2d.y - lp, c2d.y + lp);
    let in_front = m2.z - cut * length(m2.xy) > 1e-9;
    let cc = conic(m0, m1, m2, cut);
    var whole = true;
    if in_front && abs(cc[4]) >= 1e-12 {
        let e02 = cc[2] / cc[4];
        let e12 = cc[3] / cc[4];
        let he = half_extents(m0, m1, m2, cc, cut, fx, fy);
        let hx = he.x;
        let hy = he.y;
        if hx >= 0.0 && hy >= 0.0 {
            let ec = vec2<f32>(pf(10u) + fx * e02, pf(11u) + fy * e12);
            let e = sqrt(vec2<f32>(hx, hy));
            bx = vec4<f32>(min(bx.x, ec.x - e.x), max(bx.y, ec.x + e.x), min(bx.z, ec.y - e.y), max(bx.w, ec.y + e.y));
            whole = false;
        }
    }
    if whole {
        bx = vec4<f32>(0.0, f32(w), 0.0, f32(h));
    }
    let fw = f32(w);
    let fh = f32(h);
    let box_ = vec4<u32>(
        u32(clamp(floor(bx.x), 0.0, fw)),
        u32(clamp(floor(bx.y) + 1.0, 0.0, fw)),
        u32(clamp(floor(bx.z), 0.0, fh)),
        u32(clamp(floor(bx.w) + 1.0, 0.0, fh))
    );
    if box_.x >= box_.y || box_.z >= box_.w {
        hidden(i);
        return;
    }
    // Camera-facing normal and the view-dependent colour max(0.5 + SH(dir), 0).
    let dv = mean - centre;
    let flip = select(1.0, -1.0, dot(rn, dv) > 0.0);
    let dir = dv / max(length(dv), 1e-12);
    let degree = params[4];
    let b = sh_basis(dir, degree);
    let nc = (degree + 1u) * (degree + 1u);
    var colour = vec3<f32>(0.5);
    for (var k = 0u; k < nc; k++) {
        colour += b[k] * vec3<f32>(m(i, 10u + 3u * k), m(i, 11u + 3u * k), m(i, 12u + 3u * k));
    }
    let clamped = (u32(colour.x < 0.0)) | (u32(colour.y < 0.0) << 1u) | (u32(colour.z < 0.0) << 2u);
    colour = max(colour, vec3<f32>(0.0));
    // Rows shifted to the centre: t0' = fx (m0 - q02 m2), t1' = fy (m1 - q12 m2).
    let t0 = fx * (m0 - q02 * m2);
    let t1 = fy * (m1 - q12 * m2);
    let o = i * REC;
    rec[o] = t0.x;
    rec[o + 1u] = t0.y;
    rec[o + 2u] = t0.z;
    rec[o + 3u] = t1.x;
    rec[o + 4u] = t1.y;
    rec[o + 5u] = t1.z;
    rec[o + 6u] = m2.x;
    rec[o + 7u] = m2.y;
    rec[o + 8u] = m2.z;
    rec[o + 9u] = c2d.x;
    rec[o + 10u] = c2d.y;
    rec[o + 11u] = alpha0;
    rec[o + 12u] = colour.x;
    rec[o + 13u] = colour.y;
    rec[o + 14u] = colour.z;
    let nrm = rn * flip;
    rec[o + 15u] = nrm.x;
    rec[o + 16u] = nrm.y;
    rec[o + 17u] = nrm.z;
    rec[o + 18u] = -m2.z / cf[4];
    rec[o + 19u] = bitcast<f32>(box_.z);
    rec[o + 20u] = bitcast<f32>(box_.w);
    rec[o + 21u] = bitcast<f32>(box_.x);
    rec[o + 22u] = bitcast<f32>(box_.y);
    rec[o + 23u] = 0.0;
    aux[i * AUX] = rho_max;
    aux[i * AUX + 1u] = radius;
    aux[i * AUX + 2u] = flip;
    aux[i * AUX + 3u] = bitcast<f32>(clamped);
    // Tiles touched (the binning's count; `emit` walks the same tiles).
    let cv = cover(t0, t1, m2, c2d, box_, rho_max);
    var count = 0u;
    for (var ty = box_.z / TILE; ty <= (box_.w - 1u) / TILE; ty++) {
        for (var tx = box_.x / TILE; tx <= (box_.y - 1u) / TILE; tx++) {
            count += u32(touches(cv, tx, ty, w, h));
        }
    }
    keys[i] = bitcast<u32>(pc.z);
    vals[i] = i;
    counts[i] = count;
}
