@group(0) @binding(1) var<storage, read> pgrad: array<f32>;
@group(0) @binding(2) var<storage, read_write> dout: array<f32>;

// The head's output gradient: the deformed splats' mean, quaternion and log-scale gradients.
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = index(gid);
    if j >= params[0] * DOUT {
        return;
    }
    dout[j] = pgrad[(j / DOUT) * STRIDE + j % DOUT];
}
