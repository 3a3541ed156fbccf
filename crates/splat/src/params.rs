//! The named table of per-splat parameters (gsplat's strategy / ops idea): densification,
//! lifespans, the deformation and the optimiser state all follow it by name, so adding a
//! parameter is one row here and one field in `Gaussians`.

use crate::sh;

/// One per-splat parameter: its name, floats per splat as optimised, and learning-rate group
/// (3DGS's parameter groups; `sh` has a second group from column 3 on, the higher SH bands).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParamSpec {
    pub name: &'static str,
    pub width: usize,
    pub lr_group: usize,
}

/// Names in optimiser order.
pub const NAMES: [&str; 5] = ["mean", "quat", "log_scale", "opacity", "sh"];

/// Learning-rate group of the SH coefficients above degree 0 (3DGS: the DC rate / 20).
pub const SH_REST_GROUP: usize = 5;

/// The table for a model trained up to `max_sh_degree` (SH DC plus the higher coefficients up
/// to that degree form one optimised row).
pub fn table(max_sh_degree: usize) -> [ParamSpec; 5] {
    let sh_w = 3 * sh::coeffs(max_sh_degree);
    let widths = [3, 4, 2, 1, sh_w];
    std::array::from_fn(|k| ParamSpec { name: NAMES[k], width: widths[k], lr_group: k })
}

/// Position of a parameter in the table (panics on a name not in it: a programming error).
pub fn index(name: &str) -> usize {
    NAMES.iter().position(|&n| n == name).unwrap_or_else(|| panic!("no per-splat parameter named {name}"))
}
