// Least-squares SSI, step 2: sum (D - mu)(D0 - mu0) into scr[10] and sum (D - mu)^2 into
// scr[11], mu = scr[9] / n, mu0 the prior's mean from the host. q = [n, mu0].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> dep: array<f32>;
@group(0) @binding(2) var<storage, read> geo: array<vec4<f32>>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = flat(gid);
    let n = q[0];
    let mu = bitcast<f32>(atomicLoad(&scr[9])) / f32(n);
    var c = 0.0;
    var v = 0.0;
    if i < n {
        let x = dep[i] - mu;
        c = x * (geo[i].x - f(q[1]));
        v = x * x;
    }
    let tc = wsum(lid, c);
    let tv = wsum(lid, v);
    if lid == 0u {
        scr_add(10u, tc);
        scr_add(11u, tv);
    }
}
