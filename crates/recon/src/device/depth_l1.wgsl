// The confidence-weighted depth L1 (`loss::depth_l1_into`): per scored pixel
// k |e - d| with e = depth sum / alpha, k = weight c / (pixels scored); its gradient added
// into dmaps' depth-sum and alpha parts (sign(0) = +1 as f64::signum), the loss into word 3
// of loss slot params[2]. params: width, height, slot, weight (bits).

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> maps: array<f32>;
@group(0) @binding(2) var<storage, read> depth: array<f32>;
@group(0) @binding(3) var<storage, read> conf: array<f32>;
@group(0) @binding(4) var<storage, read> count: array<u32>;
@group(0) @binding(5) var<storage, read_write> dmaps: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    let i = gid.x + gid.y * nw.x * 64u;
    let n = params[0] * params[1];
    var loss = 0.0;
    if i < n {
        let a = maps[3u * n + i];
        if depth[i] > 0.0 && a > 0.05 {
            let ds = maps[4u * n + i];
            let r = ds / a - depth[i];
            let k = bitcast<f32>(params[3]) * conf[i] / f32(max(count[0], 1u));
            loss = k * abs(r);
            let de = k * select(1.0, -1.0, r < 0.0);
            dmaps[4u * n + i] += de / a;
            dmaps[3u * n + i] += -de * ds / (a * a);
        }
    }
    slots_sum(li, loss, 4u * params[2] + 3u);
}
