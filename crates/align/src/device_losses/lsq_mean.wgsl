// The public code's SSI (losses::ssi::ssi_least_squares), step 1: sum D into scr[9]. q = [n].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> dep: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = flat(gid);
    var x = 0.0;
    if i < q[0] {
        x = dep[i];
    }
    let t = wsum(lid, x);
    if lid == 0u {
        scr_add(9u, t);
    }
}
