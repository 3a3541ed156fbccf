// dL/d(field output) from the depth gradient the losses summed, through D = max(D0 + E out
// / |r|, 1e-3) (optimize::output_grad: nothing where the clamp holds). It is written here;
// L_fit (fit.wgsl) adds its own share after. q = [n, E].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> geo: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> gd: array<u32>;
@group(0) @binding(3) var<storage, read> dep: array<f32>;
@group(0) @binding(4) var<storage, read_write> dout: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = flat(gid);
    if i < q[0] {
        var g = 0.0;
        if dep[i] > 1e-3 {
            g = f(gd[i]) * f(q[1]) * geo[i].y;
        }
        dout[i] = g;
    }
}
