// A chart's depth from its field output, D = max(D0 + E out / |r|, 1e-3) (optimize::depth_of),
// and the step's accumulators zeroed: the depth gradient (binding 4) and the chart's scratch
// words (binding 5). q = [n, E]; geo = per pixel (D0, 1 / |r|, D_ref, k).
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> field_out: array<f32>;
@group(0) @binding(2) var<storage, read> geo: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> dep: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = flat(gid);
    if i < q[0] {
        let g = geo[i];
        // The operation order of fit.wgsl, so both see the same depth.
        dep[i] = max(g.x + f(q[1]) * field_out[i] * g.y, 1e-3);
        atomicStore(&gd[i], 0u);
    }
    if i < arrayLength(&scr) {
        atomicStore(&scr[i], 0u);
    }
}
