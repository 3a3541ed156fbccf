@group(0) @binding(1) var<storage, read> model: array<f32>;
@group(0) @binding(2) var<storage, read> delta: array<f32>;
@group(0) @binding(3) var<storage, read_write> shown: array<f32>;

// The deformed model: the head's deltas added to mean, quaternion and log-scale; opacity and
// colour as they are.
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = index(gid);
    if j >= params[0] * STRIDE {
        return;
    }
    let col = j % STRIDE;
    var x = model[j];
    if col < DOUT {
        x += delta[(j / STRIDE) * DOUT + col];
    }
    shown[j] = x;
}
