// q = [n, a as f32 bits]; y[i] += a x[i] (host-computed gradient terms added into a resident
// gradient).
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * 65535u * 64u;
    if i >= q[0] {
        return;
    }
    y[i] += bitcast<f32>(q[1]) * x[i];
}
