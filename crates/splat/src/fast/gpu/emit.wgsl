// The binning's pairs: each visible splat, in depth order, writes (tile, position, splat) for
// every tile it touches (the same walk as `project`'s count) from its scanned offset on, tiles
// ascending. A stable sort of (tile, position) then leaves each tile's splats front to back,
// ties by splat index (`cull::bin`'s order), and `gather` maps the positions back to splats;
// a splat's pairs in emitted order are its pairs in tile order, as the CPU reduces them.

@group(0) @binding(1) var<storage, read> rec: array<f32>;
@group(0) @binding(2) var<storage, read> aux: array<f32>;
@group(0) @binding(3) var<storage, read> order: array<u32>;
@group(0) @binding(4) var<storage, read> offsets: array<u32>;
@group(0) @binding(5) var<storage, read_write> pair_tiles: array<u32>;
@group(0) @binding(6) var<storage, read_write> pair_pos: array<u32>;
@group(0) @binding(7) var<storage, read_write> pair_src: array<u32>;

fn rv3(i: u32, o: u32) -> vec3<f32> {
    return vec3<f32>(rec[i * REC + o], rec[i * REC + o + 1u], rec[i * REC + o + 2u]);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let s = gid.x + gid.y * nw.x * 64u;
    if s >= params[0] {
        return;
    }
    var at = offsets[s];
    if offsets[s + 1u] == at {
        return;
    }
    let i = order[s];
    let w = params[1];
    let h = params[2];
    let tw = params[3];
    let o = i * REC;
    let box_ = vec4<u32>(bitcast<u32>(rec[o + 21u]), bitcast<u32>(rec[o + 22u]), bitcast<u32>(rec[o + 19u]), bitcast<u32>(rec[o + 20u]));
    let cv = cover(rv3(i, 0u), rv3(i, 3u), rv3(i, 6u), vec2<f32>(rec[o + 9u], rec[o + 10u]), box_, aux[i * AUX]);
    for (var ty = box_.z / TILE; ty <= (box_.w - 1u) / TILE; ty++) {
        for (var tx = box_.x / TILE; tx <= (box_.y - 1u) / TILE; tx++) {
            if touches(cv, tx, ty, w, h) {
                pair_tiles[at] = ty * tw + tx;
                pair_pos[at] = at;
                pair_src[at] = i;
                at++;
            }
        }
    }
}
