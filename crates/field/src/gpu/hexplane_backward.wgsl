@group(0) @binding(3) var<storage, read> dout: array<f32>;
@group(0) @binding(5) var<storage, read_write> dcoords: array<f32>;

// One invocation per point (`HexPlane::backward_with`): each plane value's gradient is dout
// times the product of the other five, scattered into the taps (`grad_add`) and, through the
// bilinear weights' slopes, into dL/d(coords) (overwritten; zero along clamped axes).
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = index(gid);
    if p >= shape[0] {
        return;
    }
    let c = shape[1];
    let scales = shape[2];
    let q = point(p);
    var dq = vec4<f32>(0.0);
    var taps: array<Tap, 6>;
    var vals: array<f32, 6>;
    for (var s = 0u; s < scales; s++) {
        for (var pl = 0u; pl < 6u; pl++) {
            taps[pl] = tap(q, s * 6u + pl);
        }
        for (var ch = 0u; ch < c; ch++) {
            let g = dout[p * scales * c + s * c + ch];
            if g == 0.0 {
                continue;
            }
            for (var pl = 0u; pl < 6u; pl++) {
                vals[pl] = value(taps[pl], ch);
            }
            for (var pl = 0u; pl < 6u; pl++) {
                var others = 1.0;
                for (var o = 0u; o < 6u; o++) {
                    if o != pl {
                        others *= vals[o];
                    }
                }
                let gp = g * others;
                let t = taps[pl];
                grad_add(t.idx.x + ch, t.w.x * gp);
                grad_add(t.idx.y + ch, t.w.y * gp);
                grad_add(t.idx.z + ch, t.w.z * gp);
                grad_add(t.idx.w + ch, t.w.w * gp);
                let v0 = data[t.idx.x + ch];
                let v1 = data[t.idx.y + ch];
                let v2 = data[t.idx.z + ch];
                let v3 = data[t.idx.w + ch];
                if t.ix {
                    dq[t.a] += gp * ((v1 - v0) * (1.0 - t.fy) + (v3 - v2) * t.fy) * f32(t.pw - 1u);
                }
                if t.iy {
                    dq[t.b] += gp * ((v2 - v0) * (1.0 - t.fx) + (v3 - v1) * t.fx) * f32(t.ph - 1u);
                }
            }
        }
    }
    for (var k = 0u; k < 4u; k++) {
        dcoords[4u * p + k] = dq[k];
    }
}
