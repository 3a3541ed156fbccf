// q = [n, scale as f32 bits]; dy[i] = scale (y[i] - t[i]): the gradient of an L2 loss.
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> y: array<f32>;
@group(0) @binding(2) var<storage, read> t: array<f32>;
@group(0) @binding(3) var<storage, read_write> dy: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x + gid.y * 65535u * 64u;
    if i >= q[0] {
        return;
    }
    dy[i] = bitcast<f32>(q[1]) * (y[i] - t[i]);
}
