// L_match (losses::matching) of one match set (view i to view j at one time): each match's
// point from i's depth against j's, sampled bilinearly at the match, their distance over the
// extent E through a Charbonnier sqrt(|e|^2 + eps^2) - eps; value into sums[slot], gradient
// into i's pixel and j's four taps. Per match 12 words: i's pixel, j's four taps, their
// weights (f32), j's world ray at the match (f32). q = [count, slot, then as f32: c_i - c_j
// (3), E, W = weight x norm].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> md: array<u32>;
@group(0) @binding(2) var<storage, read> rays_i: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> dep_i: array<f32>;
@group(0) @binding(5) var<storage, read> dep_j: array<f32>;

const EPS: f32 = 1e-3;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let m = flat(gid);
    let ww = f(q[6]);
    var x = 0.0;
    if m < q[0] {
        let o = 12u * m;
        let p = md[o];
        let t = vec4<u32>(md[o + 1u], md[o + 2u], md[o + 3u], md[o + 4u]);
        let tw = vec4<f32>(f(md[o + 5u]), f(md[o + 6u]), f(md[o + 7u]), f(md[o + 8u]));
        let rj = vec3<f32>(f(md[o + 9u]), f(md[o + 10u]), f(md[o + 11u]));
        let zj = tw.x * dep_j[t.x] + tw.y * dep_j[t.y] + tw.z * dep_j[t.z] + tw.w * dep_j[t.w];
        let ri = rays_i[p].xyz;
        let extent = f(q[5]);
        let e = (vec3<f32>(f(q[2]), f(q[3]), f(q[4])) + ri * dep_i[p] - rj * zj) / extent;
        let r = sqrt(dot(e, e) + EPS * EPS);
        x = r - EPS;
        let de = e / (r * extent);
        gi_add(p, ww * dot(de, ri));
        let gz = -ww * dot(de, rj);
        gj_add(t.x, gz * tw.x);
        gj_add(t.y, gz * tw.y);
        gj_add(t.z, gz * tw.z);
        gj_add(t.w, gz * tw.w);
    }
    grad_sum(lid, ww * x, q[1]);
}
