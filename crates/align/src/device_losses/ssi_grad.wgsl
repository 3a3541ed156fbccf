// SSI's gradient (losses::ssi::ssi_median_mad): dL/dD_i = e_i / s - [i = med] A / s
// - B / s^2 ds_i, with e_i = sign(p_i - r_i) / n, A = sum e, B = sum e (D - m) and
// ds_i = (sign(D_i - m) - [i = med] sum_j sign(D_j - m)) / n; times the weight into the depth
// gradient. q = [n, m0, s0, weight].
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
        let m = f(scr[2]);
        let s = max(f(scr[7]) / nf, 1e-12);
        let d = dep[i];
        let e = sgn((d - m) / s - (geo[i].x - f(q[1])) / f(q[2])) / nf;
        var ds = sgn(d - m) / nf;
        var g = e / s;
        if i == scr[4] {
            g -= f32(bitcast<i32>(scr[6])) / nf / s;
            ds -= f32(bitcast<i32>(scr[5])) / nf;
        }
        g -= f(scr[8]) / (s * s) * ds;
        gd_add(i, f(q[3]) * g);
    }
}
