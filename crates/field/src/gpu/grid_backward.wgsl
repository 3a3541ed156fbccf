@group(0) @binding(1) var<storage, read> uv: array<f32>;
@group(0) @binding(2) var<storage, read> dout: array<f32>;
// grad[idx_k + ch] += w_k dout[p, l * c + ch] (`MultiGrid2D::scatter_points`).
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let levels = shape[0];
    let c = shape[1];
    let i = item(gid);
    if i >= shape[2] * levels {
        return;
    }
    let p = i / levels;
    let l = i % levels;
    let t = taps(vec2<f32>(uv[2u * p], uv[2u * p + 1u]), l);
    let o = p * levels * c + l * c;
    for (var ch = 0u; ch < c; ch++) {
        let g = dout[o + ch];
        if g != 0.0 {
            add(t.idx.x + ch, t.w.x * g);
            add(t.idx.y + ch, t.w.y * g);
            add(t.idx.z + ch, t.w.z * g);
            add(t.idx.w + ch, t.w.w * g);
        }
    }
}
