// SSI's median (paper eq. 9-10) by radix selection on the depths' bits (positive f32 values
// order as their u32 bits), step 1 of level q[1] (0-3, most significant byte first): the
// histogram of byte 3 - level over the depths whose higher bytes equal the prefix found so far
// (scr[2]), into scr[16..272). q = [n, level].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> dep: array<f32>;

var<workgroup> local_hist: array<atomic<u32>, 256>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    for (var b = lid; b < 256u; b += 64u) {
        atomicStore(&local_hist[b], 0u);
    }
    workgroupBarrier();
    let i = flat(gid);
    let level = q[1];
    if i < q[0] {
        let key = bitcast<u32>(dep[i]);
        var hit = true;
        if level > 0u {
            hit = (key >> (32u - 8u * level)) == atomicLoad(&scr[2]);
        }
        if hit {
            atomicAdd(&local_hist[(key >> (24u - 8u * level)) & 255u], 1u);
        }
    }
    workgroupBarrier();
    for (var b = lid; b < 256u; b += 64u) {
        let c = atomicLoad(&local_hist[b]);
        if c > 0u {
            atomicAdd(&scr[16u + b], c);
        }
    }
}
