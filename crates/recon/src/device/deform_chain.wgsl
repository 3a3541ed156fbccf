@group(0) @binding(1) var<storage, read> model: array<f32>;
@group(0) @binding(2) var<storage, read> dcoords: array<f32>;
@group(0) @binding(3) var<storage, read_write> pgrad: array<f32>;

// The canonical centre's gradient also flows through the field's input, where the centre lies
// strictly inside the box (the clamp passes none elsewhere): dL/dc / span.
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = index(gid);
    if j >= params[0] * 3u {
        return;
    }
    let i = j / 3u;
    let k = j % 3u;
    let c = unit(model[i * STRIDE + k], k);
    if c > 0.0 && c < 1.0 {
        pgrad[i * STRIDE + k] += dcoords[4u * i + k] / pf(7u + k);
    }
}
