//! Lens distortion models, as COLMAP defines them (`src/colmap/sensor/models.h`; the OpenCV
//! ones equal OpenCV's `projectPoints` / `fisheye::projectPoints`). A model maps a point on the
//! undistorted normalised image plane (x/z, y/z) to where the lens puts it; importers use it to
//! resample distorted photographs into pinhole images (every output pixel looks up where its
//! ray lands in the source, so no iterative inverse is needed).

/// A distortion model with its coefficients (COLMAP parameter order).
#[derive(Clone, Debug, PartialEq)]
pub enum Lens {
    /// No distortion (SIMPLE_PINHOLE, PINHOLE).
    Pinhole,
    /// OpenCV radial-tangential: 1 + k1 r^2 + k2 r^4 + k3 r^6 over 1 + k4 r^2 + k5 r^4 + k6 r^6,
    /// tangential p1, p2 (SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV).
    RadTan { k: [f64; 6], p: [f64; 2] },
    /// Kannala-Brandt / OpenCV fisheye: theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8),
    /// theta = atan(r) (OPENCV_FISHEYE, SIMPLE_RADIAL_FISHEYE, RADIAL_FISHEYE).
    Fisheye { k: [f64; 4] },
    /// COLMAP's THIN_PRISM_FISHEYE: the equidistant fisheye point, then radial k1..k4,
    /// tangential p1, p2 and thin-prism sx1, sy1.
    ThinPrism { k: [f64; 4], p: [f64; 2], s: [f64; 2] },
    /// The field-of-view model of Devernay and Faugeras (COLMAP's FOV), parameter omega.
    Fov { omega: f64 },
}

/// A COLMAP camera model's pinhole part and lens.
#[derive(Clone, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub lens: Lens,
}

/// COLMAP camera models in model-id order, with their parameter counts.
pub const COLMAP_MODELS: [(&str, usize); 11] = [
    ("SIMPLE_PINHOLE", 3),
    ("PINHOLE", 4),
    ("SIMPLE_RADIAL", 4),
    ("RADIAL", 5),
    ("OPENCV", 8),
    ("OPENCV_FISHEYE", 8),
    ("FULL_OPENCV", 12),
    ("FOV", 5),
    ("SIMPLE_RADIAL_FISHEYE", 4),
    ("RADIAL_FISHEYE", 5),
    ("THIN_PRISM_FISHEYE", 12),
];

impl Intrinsics {
    /// From a COLMAP model name and its parameters (COLMAP's order).
    pub fn from_colmap(model: &str, p: &[f64]) -> Result<Intrinsics, String> {
        let Some(&(_, n)) = COLMAP_MODELS.iter().find(|(m, _)| *m == model) else {
            let names: Vec<&str> = COLMAP_MODELS.iter().map(|m| m.0).collect();
            return Err(format!("unknown camera model {model} (supported: {})", names.join(", ")));
        };
        if p.len() != n {
            return Err(format!("camera model {model} takes {n} parameters, found {}", p.len()));
        }
        if p.iter().any(|v| !v.is_finite()) {
            return Err(format!("camera model {model} has non-finite parameters {p:?}"));
        }
        let z2 = [0.0; 2];
        let (f4, f3) = (
            |l| Intrinsics { fx: p[0], fy: p[1], cx: p[2], cy: p[3], lens: l },
            |l| Intrinsics { fx: p[0], fy: p[0], cx: p[1], cy: p[2], lens: l },
        );
        let i = match model {
            "SIMPLE_PINHOLE" => f3(Lens::Pinhole),
            "PINHOLE" => f4(Lens::Pinhole),
            "SIMPLE_RADIAL" => f3(Lens::RadTan { k: [p[3], 0.0, 0.0, 0.0, 0.0, 0.0], p: z2 }),
            "RADIAL" => f3(Lens::RadTan { k: [p[3], p[4], 0.0, 0.0, 0.0, 0.0], p: z2 }),
            "OPENCV" => f4(Lens::RadTan { k: [p[4], p[5], 0.0, 0.0, 0.0, 0.0], p: [p[6], p[7]] }),
            "FULL_OPENCV" => f4(Lens::RadTan { k: [p[4], p[5], p[8], p[9], p[10], p[11]], p: [p[6], p[7]] }),
            "OPENCV_FISHEYE" => f4(Lens::Fisheye { k: [p[4], p[5], p[6], p[7]] }),
            "SIMPLE_RADIAL_FISHEYE" => f3(Lens::Fisheye { k: [p[3], 0.0, 0.0, 0.0] }),
            "RADIAL_FISHEYE" => f3(Lens::Fisheye { k: [p[3], p[4], 0.0, 0.0] }),
            "THIN_PRISM_FISHEYE" => f4(Lens::ThinPrism { k: [p[4], p[5], p[8], p[9]], p: [p[6], p[7]], s: [p[10], p[11]] }),
            "FOV" => f4(Lens::Fov { omega: p[4] }),
            _ => unreachable!("checked against COLMAP_MODELS"),
        };
        if !(i.fx > 0.0 && i.fy > 0.0) {
            return Err(format!("camera model {model} has non-positive focal length in {p:?}"));
        }
        Ok(i)
    }
}

impl Lens {
    /// Whether the model moves any point (false for zero coefficients).
    pub fn is_identity(&self) -> bool {
        match self {
            Lens::Pinhole => true,
            Lens::RadTan { k, p } => k.iter().chain(p).all(|&c| c == 0.0),
            Lens::Fisheye { .. } | Lens::ThinPrism { .. } => false, // equidistant, not pinhole
            Lens::Fov { omega } => *omega == 0.0,
        }
    }

    /// Undistorted normalised image point (x, y) to the distorted one.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        match self {
            Lens::Pinhole => (x, y),
            Lens::RadTan { k, p } => {
                let r2 = x * x + y * y;
                let (r4, r6) = (r2 * r2, r2 * r2 * r2);
                let radial = (1.0 + k[0] * r2 + k[1] * r4 + k[2] * r6) / (1.0 + k[3] * r2 + k[4] * r4 + k[5] * r6);
                (x * radial + 2.0 * p[0] * x * y + p[1] * (r2 + 2.0 * x * x), y * radial + 2.0 * p[1] * x * y + p[0] * (r2 + 2.0 * y * y))
            }
            Lens::Fisheye { k } => {
                let r = (x * x + y * y).sqrt();
                if r <= f64::EPSILON {
                    return (x, y);
                }
                let t = r.atan();
                let t2 = t * t;
                let td = t * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
                (x * td / r, y * td / r)
            }
            Lens::ThinPrism { k, p, s } => {
                let r = (x * x + y * y).sqrt();
                let (u, v) = if r > f64::EPSILON { (r.atan() * x / r, r.atan() * y / r) } else { (x, y) };
                let r2 = u * u + v * v;
                let radial = r2 * (k[0] + r2 * (k[1] + r2 * (k[2] + r2 * k[3])));
                (
                    u + u * radial + 2.0 * p[0] * u * v + p[1] * (r2 + 2.0 * u * u) + s[0] * r2,
                    v + v * radial + 2.0 * p[1] * u * v + p[0] * (r2 + 2.0 * v * v) + s[1] * r2,
                )
            }
            Lens::Fov { omega } => {
                let (r2, w2) = (x * x + y * y, omega * omega);
                // Series where the closed form is 0 / 0. For small omega COLMAP reuses its
                // undistortion's series (1 + w2 r2 / 3 - w2 / 12), whose w2 terms have the wrong
                // sign here (a < 1e-5 relative difference); this is the distortion's own.
                let factor = if w2 < 1e-4 {
                    1.0 + w2 / 12.0 - w2 * r2 / 3.0
                } else if r2 < 1e-4 {
                    let th = (omega / 2.0).tan();
                    -2.0 * th * (4.0 * r2 * th * th - 3.0) / (3.0 * omega)
                } else {
                    let r = r2.sqrt();
                    (r * 2.0 * (omega / 2.0).tan()).atan() / (r * omega)
                };
                (x * factor, y * factor)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_colmap_model_parses_with_its_parameter_count_and_zero_coefficients_are_pinhole_or_equidistant() {
        for (model, n) in COLMAP_MODELS {
            let mut p = vec![0.0; n];
            p[0] = 500.0;
            if n > 3 && !matches!(model, "SIMPLE_RADIAL" | "RADIAL" | "SIMPLE_RADIAL_FISHEYE" | "RADIAL_FISHEYE") {
                p[1] = 500.0; // fy
            }
            let i = Intrinsics::from_colmap(model, &p).unwrap_or_else(|e| panic!("{model}: {e}"));
            assert_eq!((i.fx, i.fy), (500.0, 500.0), "{model}");
            assert!(Intrinsics::from_colmap(model, &p[..n - 1]).is_err());
            let (x, y) = i.lens.distort(0.3, -0.2);
            match model {
                // Zero coefficients: the pinhole models, and the equidistant fisheye (theta = atan r).
                "OPENCV_FISHEYE" | "SIMPLE_RADIAL_FISHEYE" | "RADIAL_FISHEYE" | "THIN_PRISM_FISHEYE" => {
                    let r = (0.3f64 * 0.3 + 0.2 * 0.2).sqrt();
                    let s = r.atan() / r;
                    assert!((x - 0.3 * s).abs() < 1e-12 && (y + 0.2 * s).abs() < 1e-12, "{model}");
                }
                _ => assert!((x - 0.3).abs() < 1e-12 && (y + 0.2).abs() < 1e-12, "{model}: {x} {y}"),
            }
        }
        assert!(Intrinsics::from_colmap("KANNALA", &[1.0]).is_err());
        assert!(Intrinsics::from_colmap("PINHOLE", &[1.0, f64::NAN, 0.0, 0.0]).is_err());
    }

    #[test]
    fn fov_series_branches_match_the_closed_form() {
        let closed = |omega: f64, r: f64| (r * 2.0 * (omega / 2.0).tan()).atan() / (r * omega);
        let l = Lens::Fov { omega: 0.9 };
        let (x, _) = l.distort(0.005, 0.0); // r^2 < 1e-4: series in r
        assert!((x / 0.005 - closed(0.9, 0.005)).abs() < 1e-6);
        let l = Lens::Fov { omega: 0.005 }; // omega^2 < 1e-4: series in omega
        let (x, _) = l.distort(0.4, 0.0);
        assert!((x / 0.4 - closed(0.005, 0.4)).abs() < 1e-6);
    }
}
