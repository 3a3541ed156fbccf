@group(0) @binding(2) var<storage, read> zdata: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

// out[p, ch] += (1 - f) data[i0, ch] + f data[i1, ch] (`Grid1D::add_point`).
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let a = zlocate(gid);
    if !a.ok {
        return;
    }
    for (var ch = 0u; ch < a.c; ch++) {
        out[a.p * a.c + ch] += (1.0 - a.t.f) * zdata[a.t.i0 * a.c + ch] + a.t.f * zdata[a.t.i1 * a.c + ch];
    }
}
