// Least-squares SSI, step 3: (s, t) = argmin |s D + t - D0|^2 in closed form, the mean
// |s D + t - D0| times the weight into sums[slot], sum sign(res) into scr[13] (i32) and
// sum sign(res) / n D into scr[12]. q = [n, slot, mu0, weight].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> dep: array<f32>;
@group(0) @binding(2) var<storage, read> geo: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = flat(gid);
    let n = q[0];
    let nf = f32(n);
    let mu = bitcast<f32>(atomicLoad(&scr[9])) / nf;
    let c = bitcast<f32>(atomicLoad(&scr[10])) / nf;
    let v = max(bitcast<f32>(atomicLoad(&scr[11])) / nf, 1e-12);
    let s = c / v;
    let t = f(q[2]) - s * mu;
    var x = 0.0;
    var e = 0.0;
    var ed = 0.0;
    if i < n {
        let d = dep[i];
        let r = s * d + t - geo[i].x;
        x = abs(r) / nf;
        e = sgn(r);
        ed = e / nf * d;
    }
    grad_sum(lid, f(q[3]) * x, q[1]);
    let te = wsum(lid, e);
    let ted = wsum(lid, ed);
    if lid == 0u {
        atomicAdd(&scr[13], bitcast<u32>(i32(te)));
        scr_add(12u, ted);
    }
}
