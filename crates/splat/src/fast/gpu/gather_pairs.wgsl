// After the sort by tile: each pair's splat, and for each emitted position where its pair now
// lies (the per-splat reduction reads a splat's pairs in emitted order). params: pairs.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> sorted_pos: array<u32>;
@group(0) @binding(2) var<storage, read> pair_src: array<u32>;
@group(0) @binding(3) var<storage, read_write> pair_splats: array<u32>;
@group(0) @binding(4) var<storage, read_write> inv: array<u32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let k = gid.x + gid.y * nw.x * 64u;
    if k >= params[0] {
        return;
    }
    let p = sorted_pos[k];
    pair_splats[k] = pair_src[p];
    inv[p] = k;
}
