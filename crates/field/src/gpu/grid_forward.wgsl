@group(0) @binding(1) var<storage, read> data: array<f32>;
@group(0) @binding(2) var<storage, read> uv: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

// out[p, l * c + ch] = sum_k w_k data[idx_k + ch].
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
        out[o + ch] = t.w.x * data[t.idx.x + ch] + t.w.y * data[t.idx.y + ch] + t.w.z * data[t.idx.z + ch] + t.w.w * data[t.idx.w + ch];
    }
}
