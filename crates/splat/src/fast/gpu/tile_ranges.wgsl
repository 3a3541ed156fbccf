// Per tile [start, end) of its pairs in the tile-sorted pair list (tiles without pairs keep
// the zeroed [0, 0)). params: pairs.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> tiles: array<u32>;
@group(0) @binding(2) var<storage, read_write> ranges: array<u32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let k = gid.x + gid.y * nw.x * 64u;
    let m = params[0];
    if k >= m {
        return;
    }
    let t = tiles[k];
    if k == 0u || tiles[k - 1u] != t {
        ranges[2u * t] = k;
    }
    if k + 1u == m || tiles[k + 1u] != t {
        ranges[2u * t + 1u] = k + 1u;
    }
}
