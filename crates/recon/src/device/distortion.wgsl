// 2DGS's depth distortion term (the trainer's `distortion_weight`): the mean of the render's
// distortion map times the weight, added into word 3 of loss slot params[2]; its gradient,
// weight / N per pixel, written into dmaps' distortion part. params: width, height, slot,
// weight (bits).

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> maps: array<f32>;
@group(0) @binding(2) var<storage, read_write> dmaps: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = gid.x + gid.y * nw.x * 64u;
    let n = params[0] * params[1];
    let k = bitcast<f32>(params[3]) / f32(n);
    var loss = 0.0;
    if i < n {
        loss = k * maps[9u * n + i];
        dmaps[9u * n + i] = k;
    }
    slots_sum(li, loss, 4u * params[2] + 3u);
}
