@group(0) @binding(2) var<storage, read> data: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

// out[p, l * c + ch] = sum_k w_k data[idx_k + ch].
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let a = locate(gid);
    if !a.ok {
        return;
    }
    let t = a.t;
    for (var ch = 0u; ch < a.c; ch++) {
        out[a.o + ch] = t.w.x * data[t.idx.x + ch] + t.w.y * data[t.idx.y + ch] + t.w.z * data[t.idx.z + ch] + t.w.w * data[t.idx.w + ch];
    }
}
