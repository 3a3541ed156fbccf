// One Adam step over the packed model (`uf_field::adam::span` per column group, the splats'
// rows of `uf_splat::params::table`): columns past params[1] (SH coefficients above the
// degree this scene trains) stay as they are. Opacity logits are then capped
// (`max_opacity_logit`). Splats whose lifespan factor `fac` is 0 (left out of the step's
// frame) are not stepped: the CPU's selective Adam. params: words, optimised columns, then
// f32 bits: the learning rates
// of groups 0-5 (mean, quat, log-scale, opacity, SH DC, higher SH), beta1, beta2, eps,
// 1 - beta1^t, 1 - beta2^t, the opacity cap.

@group(0) @binding(0) var<storage, read> params: array<u32>;
@group(0) @binding(1) var<storage, read> grad: array<f32>;
@group(0) @binding(2) var<storage, read_write> m: array<f32>;
@group(0) @binding(3) var<storage, read_write> v: array<f32>;
@group(0) @binding(4) var<storage, read_write> model: array<f32>;
@group(0) @binding(5) var<storage, read> fac: array<f32>;

const STRIDE: u32 = 58u;

fn pf(i: u32) -> f32 {
    return bitcast<f32>(params[i]);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nw: vec3<u32>) {
    let j = gid.x + gid.y * nw.x * 64u;
    if j >= params[0] {
        return;
    }
    let col = j % STRIDE;
    if col >= params[1] || fac[j / STRIDE] == 0.0 {
        return;
    }
    var group = 5u;
    if col < 3u {
        group = 0u;
    } else if col < 7u {
        group = 1u;
    } else if col < 9u {
        group = 2u;
    } else if col == 9u {
        group = 3u;
    } else if col < 13u {
        group = 4u;
    }
    let b1 = pf(8u);
    let b2 = pf(9u);
    let g = grad[j];
    let mi = b1 * m[j] + (1.0 - b1) * g;
    let vi = b2 * v[j] + (1.0 - b2) * g * g;
    m[j] = mi;
    v[j] = vi;
    var p = model[j] - pf(2u + group) * (mi / pf(11u)) / (sqrt(vi / pf(12u)) + pf(10u));
    if col == 9u {
        p = min(p, pf(13u));
    }
    model[j] = p;
}
