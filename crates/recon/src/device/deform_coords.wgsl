@group(0) @binding(1) var<storage, read> model: array<f32>;
@group(0) @binding(2) var<storage, read_write> coords: array<f32>;

// The field's input per splat: its centre in the box (clamped to [0, 1]) and the time.
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = index(gid);
    if i >= params[0] {
        return;
    }
    for (var k = 0u; k < 3u; k++) {
        coords[4u * i + k] = clamp(unit(model[i * STRIDE + k], k), 0.0, 1.0);
    }
    coords[4u * i + 3u] = pf(10u);
}
