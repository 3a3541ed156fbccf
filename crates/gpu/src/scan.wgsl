// Exclusive prefix sum of u32 words in blocks of 1,024 (256 invocations x 4 words): `block`
// scans each block in place and writes its total to `sums`; once `sums` has itself been
// scanned, `add` adds each block's offset. params: length, blocks.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> sums: array<u32>;

var<workgroup> part: array<u32, 256>;

@compute @workgroup_size(256)
fn block(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wg.x + wg.y * 65535u;
    if b >= params[1] {
        return;
    }
    let n = params[0];
    let base = b * 1024u + lid.x * 4u;
    var v = array<u32, 4>();
    var s = 0u;
    for (var k = 0u; k < 4u; k++) {
        var x = 0u;
        if base + k < n {
            x = data[base + k];
        }
        v[k] = s;
        s += x;
    }
    part[lid.x] = s;
    workgroupBarrier();
    for (var off = 1u; off < 256u; off *= 2u) {
        var add = 0u;
        if lid.x >= off {
            add = part[lid.x - off];
        }
        workgroupBarrier();
        part[lid.x] += add;
        workgroupBarrier();
    }
    let before = part[lid.x] - s;
    for (var k = 0u; k < 4u; k++) {
        if base + k < n {
            data[base + k] = before + v[k];
        }
    }
    if lid.x == 255u {
        sums[b] = part[255];
    }
}

@compute @workgroup_size(256)
fn add(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wg.x + wg.y * 65535u;
    if b >= params[1] {
        return;
    }
    let n = params[0];
    let off = sums[b];
    for (var k = 0u; k < 4u; k++) {
        let i = b * 1024u + lid.x * 4u + k;
        if i < n {
            data[i] += off;
        }
    }
}
