// SSI's value (losses::ssi::ssi_median_mad): the L1 between p = (D - m) / s, s = max(mean
// |D - m|, 1e-12), and the prior's r = (D0 - m0) / s0 (m0, s0 from the host), its mean times
// the weight into sums[slot]; sum sign(p - r) into scr[6] (i32) and sum sign(p - r) / n
// (D - m) into scr[8] (f32) for the gradient. q = [n, slot, m0, s0, weight].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> dep: array<f32>;
@group(0) @binding(2) var<storage, read> geo: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = flat(gid);
    let n = q[0];
    let nf = f32(n);
    let m = bitcast<f32>(atomicLoad(&scr[2]));
    let s = max(bitcast<f32>(atomicLoad(&scr[7])) / nf, 1e-12);
    var x = 0.0;
    var e = 0.0;
    var b = 0.0;
    if i < n {
        let d = dep[i];
        let diff = (d - m) / s - (geo[i].x - f(q[2])) / f(q[3]);
        x = abs(diff) / nf;
        e = sgn(diff);
        b = e / nf * (d - m);
    }
    grad_sum(lid, f(q[4]) * x, q[1]);
    let te = wsum(lid, e);
    let tb = wsum(lid, b);
    if lid == 0u {
        atomicAdd(&scr[6], bitcast<u32>(i32(te)));
        scr_add(8u, tb);
    }
}
