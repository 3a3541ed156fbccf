// The deformation's kernels (`deformation.rs` on the packed model, STRIDE words per splat:
// mean 0-2, quat 3-6, log-scale 7-8, the head's DOUT = 9 outputs in the same order). params:
// [splats, 0, 0, 0], then f32 bits: the box's lower corner (3), its span (3), the time t.

@group(0) @binding(0) var<storage, read> params: array<u32>;

const STRIDE: u32 = 58u;
const DOUT: u32 = 9u;

fn pf(i: u32) -> f32 {
    return bitcast<f32>(params[i]);
}

fn index(gid: vec3<u32>) -> u32 {
    return gid.x + gid.y * 65535u * 64u;
}

// Where centre coordinate k of splat i lies in the box, unclamped.
fn unit(model_k: f32, k: u32) -> f32 {
    return (model_k - pf(4u + k)) / pf(7u + k);
}
