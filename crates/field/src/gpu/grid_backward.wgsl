@group(0) @binding(2) var<storage, read> dout: array<f32>;

// grad[idx_k + ch] += w_k dout[p, l * c + ch] (`MultiGrid2D::scatter_points`).
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let a = locate(gid);
    if !a.ok {
        return;
    }
    let t = a.t;
    for (var ch = 0u; ch < a.c; ch++) {
        let g = dout[a.o + ch];
        if g != 0.0 {
            grad_add(t.idx.x + ch, t.w.x * g);
            grad_add(t.idx.y + ch, t.w.y * g);
            grad_add(t.idx.z + ch, t.w.z * g);
            grad_add(t.idx.w + ch, t.w.w * g);
        }
    }
}
