// L_fit (losses/fit.rs) of one chart on the device, from the field output: D = max(D0 + E out
// / |r|, 1e-3) (`State::depth`), then c |D - D_ref| - alpha log c with c = 1 + exp(theta) at
// the reference pixels. Adds dL/dtheta into the confidence's resident gradient and dL/dout
// into the output gradient the host uploaded (its other losses' part), and sums the value
// into loss[slot] (binding 3, uf_gpu::workgroup_sum).
// q = [n, slot, E, alpha, weight] (the last three as f32 bits).
// geo = per pixel (D0, 1 / |r|, D_ref, k), k = w_ref / sum w_ref (0 off the reference).
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> field_out: array<f32>;
@group(0) @binding(2) var<storage, read> geo: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> theta: array<f32>;
@group(0) @binding(5) var<storage, read_write> gtheta: array<f32>;
@group(0) @binding(6) var<storage, read_write> dout: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = gid.x + gid.y * 65535u * 64u;
    let e = bitcast<f32>(q[2]);
    let alpha = bitcast<f32>(q[3]);
    let weight = bitcast<f32>(q[4]);
    var x = 0.0;
    if i < q[0] {
        let g = geo[i];
        if g.w > 0.0 {
            let raw = g.x + e * field_out[i] * g.y;
            let d = max(raw, 1e-3);
            let ec = exp(theta[i]);
            let c = 1.0 + ec;
            let r = d - g.z;
            let k = weight * g.w;
            x = k * (c * abs(r) - alpha * log(c));
            gtheta[i] += k * (abs(r) - alpha / c) * ec;
            // The clamp passes no gradient (as the host's dD/dout).
            if raw > 1e-3 {
                dout[i] += k * c * sign(r) * e * g.y;
            }
        }
    }
    grad_sum(lid, x, q[1]);
}
