// Least-squares SSI, step 4: dL/dD_i = e_i s + ds/dD_i (sum e D - mu sum e) - s / n sum e,
// e_i = sign(res_i) / n, s = c / v; times the weight into the depth gradient.
// q = [n, mu0, weight].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> dep: array<f32>;
@group(0) @binding(2) var<storage, read> geo: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> scr: array<u32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = flat(gid);
    let n = q[0];
    if i < n {
        let nf = f32(n);
        let mu0 = f(q[1]);
        let mu = f(scr[9]) / nf;
        let c = f(scr[10]) / nf;
        let v = max(f(scr[11]) / nf, 1e-12);
        let s = c / v;
        let t = mu0 - s * mu;
        let se = f32(bitcast<i32>(scr[13])) / nf;
        let sed = f(scr[12]);
        let d = dep[i];
        let d0 = geo[i].x;
        let e = sgn(s * d + t - d0) / nf;
        let dc = (d0 - mu0) / nf;
        let dv = 2.0 * (d - mu) / nf;
        let dsd = (dc * v - c * dv) / (v * v);
        gd_add(i, f(q[2]) * (e * s + dsd * (sed - mu * se) - s / nf * se));
    }
}
