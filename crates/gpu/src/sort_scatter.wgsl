// One pass of the radix sort, stable: each key goes to its (digit, block) slot from the
// scanned histogram plus the number of keys of the same digit before it in its block. That
// rank comes from a scan over the block of per-invocation digit counts, 16 digits packed as
// 16-bit fields in 8 words. params: length, shift, blocks.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> keys_in: array<u32>;
@group(0) @binding(2) var<storage, read> vals_in: array<u32>;
@group(0) @binding(3) var<storage, read> hist: array<u32>;
@group(0) @binding(4) var<storage, read_write> keys_out: array<u32>;
@group(0) @binding(5) var<storage, read_write> vals_out: array<u32>;

var<workgroup> c: array<u32, 2048>;

@compute @workgroup_size(256)
fn main(@builtin(workgroup_id) wg: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let b = wg.x + wg.y * 65535u;
    let n = params[0];
    let blocks = params[2];
    let t = lid.x;
    let i = b * 256u + t;
    let valid = i < n && b < blocks;
    var key = 0u;
    var d = 0u;
    if valid {
        key = keys_in[i];
        d = (key >> params[1]) & 15u;
    }
    for (var w = 0u; w < 8u; w++) {
        c[w * 256u + t] = 0u;
    }
    if valid {
        c[(d >> 1u) * 256u + t] = 1u << (16u * (d & 1u));
    }
    workgroupBarrier();
    for (var off = 1u; off < 256u; off *= 2u) {
        var add = array<u32, 8>();
        if t >= off {
            for (var w = 0u; w < 8u; w++) {
                add[w] = c[w * 256u + t - off];
            }
        }
        workgroupBarrier();
        for (var w = 0u; w < 8u; w++) {
            c[w * 256u + t] += add[w];
        }
        workgroupBarrier();
    }
    if valid {
        let rank = ((c[(d >> 1u) * 256u + t] >> (16u * (d & 1u))) & 0xffffu) - 1u;
        let dst = hist[d * blocks + b] + rank;
        keys_out[dst] = key;
        vals_out[dst] = vals_in[i];
    }
}
