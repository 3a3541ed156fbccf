// Step 2 of a radix level, one invocation: the bucket that holds the rank still sought (scr[3];
// (n - 1) / 2 at level 0, the lower median as losses::ssi and torch.median take it) is appended
// to the prefix (scr[2]) and the histogram cleared. After the last level scr[2] holds the
// median's bits, and the median's index (scr[4]) is set up for ssi_stats' atomicMin.
// q = [n, level].
@group(0) @binding(0) var<storage, read> q: array<u32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x == 0u && gid.y == 0u {
        let level = q[1];
        var k = (q[0] - 1u) / 2u;
        var prefix = 0u;
        if level > 0u {
            k = atomicLoad(&scr[3]);
            prefix = atomicLoad(&scr[2]);
        }
        var cum = 0u;
        var b = 0u;
        for (; b < 255u; b++) {
            let c = atomicLoad(&scr[16u + b]);
            if cum + c > k {
                break;
            }
            cum += c;
        }
        atomicStore(&scr[2], (prefix << 8u) | b);
        atomicStore(&scr[3], k - cum);
        for (var j = 0u; j < 256u; j++) {
            atomicStore(&scr[16u + j], 0u);
        }
        if level == 3u {
            atomicStore(&scr[4], 0xffffffffu);
        }
    }
}
