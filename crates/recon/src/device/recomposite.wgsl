// A target with alpha moved onto the step's random background (`uf_io::images::recomposite`):
// c + (1 - alpha) (to - from), clamped to [0, 1]. params: [pixels], then f32 bits: from (3),
// to (3).

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> image: array<f32>;
@group(0) @binding(2) var<storage, read> alpha: array<f32>;
@group(0) @binding(3) var<storage, read_write> out: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x + gid.y * 65535u * 64u;
    if j >= 3u * params[0] {
        return;
    }
    let k = j % 3u;
    let d = bitcast<f32>(params[4u + k]) - bitcast<f32>(params[1u + k]);
    out[j] = clamp(image[j] + (1.0 - alpha[j / 3u]) * d, 0.0, 1.0);
}
