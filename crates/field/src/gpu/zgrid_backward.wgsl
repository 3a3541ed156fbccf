@group(0) @binding(2) var<storage, read> dout: array<f32>;

// grad[i0, ch] += (1 - f) dout[p, ch], grad[i1, ch] += f dout[p, ch] (`Grid1D::scatter_point`).
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let a = zlocate(gid);
    if !a.ok {
        return;
    }
    for (var ch = 0u; ch < a.c; ch++) {
        let g = dout[a.p * a.c + ch];
        if g != 0.0 {
            grad_add(a.t.i0 * a.c + ch, (1.0 - a.t.f) * g);
            grad_add(a.t.i1 * a.c + ch, a.t.f * g);
        }
    }
}
