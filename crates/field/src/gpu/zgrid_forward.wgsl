@group(0) @binding(1) var<storage, read> zdata: array<f32>;
@group(0) @binding(2) var<storage, read> u: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

// out[p, ch] += (1 - f) data[i0, ch] + f data[i1, ch] (`Grid1D::add_point`).
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let p = gid.x + gid.y * 65535u * 64u;
    let c = zshape[1];
    if p >= zshape[2] {
        return;
    }
    let t = ztap(u[p]);
    for (var ch = 0u; ch < c; ch++) {
        out[p * c + ch] += (1.0 - t.f) * zdata[t.i0 * c + ch] + t.f * zdata[t.i1 * c + ch];
    }
}
