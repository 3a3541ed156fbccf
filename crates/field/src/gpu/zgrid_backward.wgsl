@group(0) @binding(1) var<storage, read> u: array<f32>;
@group(0) @binding(2) var<storage, read> dout: array<f32>;

// grad[i0, ch] += (1 - f) dout[p, ch], grad[i1, ch] += f dout[p, ch] (`Grid1D::scatter_point`).
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x + gid.y * 65535u * 64u;
    let c = zshape[1];
    if p >= zshape[2] {
        return;
    }
    let t = ztap(u[p]);
    for (var ch = 0u; ch < c; ch++) {
        let g = dout[p * c + ch];
        if g != 0.0 {
            add(t.i0 * c + ch, (1.0 - t.f) * g);
            add(t.i1 * c + ch, t.f * g);
        }
    }
}
