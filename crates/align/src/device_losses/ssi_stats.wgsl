// SSI once the median m is known (scr[2]): the median element's index (the smallest index
// with m's bits) into scr[4], sum |D - m| into scr[7] (f32) and sum sign(D - m) into scr[5]
// (i32). q = [n].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> dep: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = flat(gid);
    let mk = atomicLoad(&scr[2]);
    let m = bitcast<f32>(mk);
    var a = 0.0;
    var s = 0.0;
    if i < q[0] {
        let d = dep[i];
        if bitcast<u32>(d) == mk {
            atomicMin(&scr[4], i);
        }
        a = abs(d - m);
        s = sgn(d - m);
    }
    let ta = wsum(lid, a);
    let ts = wsum(lid, s);
    if lid == 0u {
        scr_add(7u, ta);
        atomicAdd(&scr[5], bitcast<u32>(i32(ts)));
    }
}
