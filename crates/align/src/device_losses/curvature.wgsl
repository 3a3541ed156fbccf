// L_struct, step 2: the curvature k = mean over the 4 neighbours of (1 - n . n_nb) of the
// depth's and of the prior's normals, (k, k0) at pixels at least 2 from the border where both
// exist, (-1, -1) elsewhere (a curvature is never below -4 f32 eps), and their count into
// scr[1]. q = [w, h].
@group(0) @binding(0) var<storage, read> q: array<u32>;
@group(0) @binding(1) var<storage, read> nrm: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> kv: array<vec2<f32>>;

// o = 0: the depth's normals, 1: the prior's.
fn curv(i: u32, w: u32, o: u32) -> f32 {
    let ni = nrm[2u * i + o];
    if ni.w <= 0.0 {
        return -1.0;
    }
    var nb = array<u32, 4>(i - 1u, i + 1u, i - w, i + w);
    var s = 0.0;
    for (var k = 0u; k < 4u; k++) {
        let nj = nrm[2u * nb[k] + o];
        if nj.w <= 0.0 {
            return -1.0;
        }
        s += 1.0 - dot(ni.xyz, nj.xyz);
    }
    return 0.25 * s;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let i = flat(gid);
    let w = q[0];
    let h = q[1];
    var both = 0.0;
    if i < w * h {
        let x = i % w;
        let y = i / w;
        var k = vec2<f32>(-1.0);
        if x >= 2u && y >= 2u && x + 2u < w && y + 2u < h {
            let kc = curv(i, w, 0u);
            let k0 = curv(i, w, 1u);
            if kc > -0.5 && k0 > -0.5 {
                k = vec2<f32>(kc, k0);
                both = 1.0;
            }
        }
        kv[i] = k;
    }
    let c = wsum(lid, both);
    if lid == 0u && c > 0.0 {
        atomicAdd(&scr[1], u32(c));
    }
}
