//! The annular sector: the shape of every electrode of a layout (docs/design-space.md).
//!
//! A sector is the set r_in ≤ r ≤ r_out, |ψ − ψ_c| ≤ β in polar coordinates about the disk
//! axis, with half-span β and bisector direction ψ_c. Its area, first and second moments
//! are closed forms; the capacitance of a tilted disk facing it (eq. 2 for a finite plate)
//! follows from them to second order in the displacement.

/// An annular sector in the plate plane (m, rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sector {
    /// Inner radius r_in (m).
    pub inner_m: f64,
    /// Outer radius r_out (m).
    pub outer_m: f64,
    /// Half-span β (rad), 0 < β ≤ π.
    pub half_span_rad: f64,
    /// Direction ψ_c of the bisector (rad, from +x towards +y).
    pub direction_rad: f64,
}

/// The disk's height field over the plate, z(X, Y) = z + Y·θ − X·φ (eq. 1 without the
/// lateral offsets, which change it only at second order).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Plane {
    pub z_m: f64,
    pub theta_rad: f64,
    pub phi_rad: f64,
}

impl Plane {
    /// Height of the disk at (X, Y) (m).
    pub fn height_m(&self, x_m: f64, y_m: f64) -> f64 {
        self.z_m + y_m * self.theta_rad - x_m * self.phi_rad
    }
}

impl Sector {
    /// Area A = β (r_out² − r_in²) (m²).
    pub fn area_m2(&self) -> f64 {
        self.half_span_rad * (self.outer_m.powi(2) - self.inner_m.powi(2))
    }

    /// Distance of the centroid from the axis, r_c = (2/3)(r_out³ − r_in³)/(r_out² − r_in²)
    /// · sin β / β (m).
    pub fn centroid_radius_m(&self) -> f64 {
        let (a, b, beta) = (self.inner_m, self.outer_m, self.half_span_rad);
        2.0 / 3.0 * (b.powi(3) - a.powi(3)) / (b * b - a * a) * beta.sin() / beta
    }

    /// Centroid (X, Y) (m).
    pub fn centroid_m(&self) -> [f64; 2] {
        let r = self.centroid_radius_m();
        [r * self.direction_rad.cos(), r * self.direction_rad.sin()]
    }

    /// Second moments in the sector's own frame (x' along the bisector):
    /// [∫x'² dA, ∫y'² dA] = (r_out⁴ − r_in⁴)/4 · [β + sin β cos β, β − sin β cos β] (m⁴).
    pub fn own_second_moments_m4(&self) -> [f64; 2] {
        let (a, b, beta) = (self.inner_m, self.outer_m, self.half_span_rad);
        let radial = (b.powi(4) - a.powi(4)) / 4.0;
        let sc = beta.sin() * beta.cos();
        [radial * (beta + sc), radial * (beta - sc)]
    }

    /// Second moments about the disk axis in the plate frame: [∫X² dA, ∫Y² dA, ∫XY dA] (m⁴).
    pub fn second_moments_m4(&self) -> [f64; 3] {
        let [u, v] = self.own_second_moments_m4();
        let (s, c) = self.direction_rad.sin_cos();
        [
            u * c * c + v * s * s,
            u * s * s + v * c * c,
            (u - v) * s * c,
        ]
    }

    /// Capacitance (F) between this sector at gap `gap_m` above the disk's null plane and the
    /// disk at `plane`, to second order: C = (ε/h)·∫(1 + z/h + z²/h²) dA with z the disk
    /// height (eq. 2 for a finite plate). `top`: the electrode above the disk (gap h − z),
    /// else below (gap h + z).
    pub fn capacitance_f(&self, eps_f_m: f64, gap_m: f64, plane: &Plane, top: bool) -> f64 {
        let sign = if top { 1.0 } else { -1.0 };
        let [cx, cy] = self.centroid_m();
        let area = self.area_m2();
        let [xx, yy, xy] = self.second_moments_m4();
        // z = z0 + Y θ − X φ; the electrode sees sign·z
        let (z0, a, b) = (
            sign * plane.z_m,
            -sign * plane.phi_rad,
            sign * plane.theta_rad,
        );
        let first = z0 * area + a * cx * area + b * cy * area;
        let second = z0 * z0 * area
            + 2.0 * z0 * (a * cx + b * cy) * area
            + a * a * xx
            + b * b * yy
            + 2.0 * a * b * xy;
        eps_f_m / gap_m * (area + first / gap_m + second / (gap_m * gap_m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::quadrature::integrate;
    use std::f64::consts::PI;

    fn sectors() -> Vec<Sector> {
        vec![
            Sector {
                inner_m: 5.9e-3,
                outer_m: 37.7e-3,
                half_span_rad: 85f64.to_radians() / 2.0,
                direction_rad: PI,
            },
            Sector {
                inner_m: 0.0,
                outer_m: 20e-3,
                half_span_rad: PI / 4.0,
                direction_rad: -PI / 2.0,
            },
            Sector {
                inner_m: 39.5e-3,
                outer_m: 41e-3,
                half_span_rad: 0.18,
                direction_rad: 0.3,
            },
        ]
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a / b - 1.0).abs()
    }

    #[test]
    fn area_centroid_and_second_moments_match_quadrature() {
        for s in sectors() {
            let area = integrate(&s, |_, _| 1.0);
            assert!(rel(s.area_m2(), area) < 1e-12, "{s:?}");
            let [cx, cy] = s.centroid_m();
            let (mx, my) = (integrate(&s, |x, _| x), integrate(&s, |_, y| y));
            let scale = s.outer_m * area;
            assert!((cx * area - mx).abs() < 1e-12 * scale, "{s:?}");
            assert!((cy * area - my).abs() < 1e-12 * scale, "{s:?}");
            let [xx, yy, xy] = s.second_moments_m4();
            let scale = s.outer_m.powi(2) * area;
            for (closed, f) in [
                (
                    xx,
                    Box::new(|x: f64, _: f64| x * x) as Box<dyn Fn(f64, f64) -> f64>,
                ),
                (yy, Box::new(|_: f64, y: f64| y * y)),
                (xy, Box::new(|x: f64, y: f64| x * y)),
            ] {
                assert!((closed - integrate(&s, f)).abs() < 1e-12 * scale, "{s:?}");
            }
        }
    }

    #[test]
    fn capacitance_of_a_tilted_disk_matches_quadrature_of_eps_over_the_local_gap() {
        let (eps, h) = (1.0017e-11, 134e-6);
        // displacements up to ~0.5 µm at the electrodes: the third-order term (|z|/h)³ stays
        // below 1e-7, while the second-order term (~1e-5) is resolved
        let planes = [
            Plane {
                z_m: 0.3e-6,
                theta_rad: 0.0,
                phi_rad: 0.0,
            },
            Plane {
                z_m: -0.1e-6,
                theta_rad: 6e-6,
                phi_rad: -9e-6,
            },
            Plane {
                z_m: 0.0,
                theta_rad: -1.1e-5,
                phi_rad: 0.4e-5,
            },
        ];
        for s in sectors() {
            for p in &planes {
                for top in [true, false] {
                    let sign = if top { 1.0 } else { -1.0 };
                    let exact = integrate(&s, |x, y| eps / (h - sign * p.height_m(x, y)));
                    let c = s.capacitance_f(eps, h, p, top);
                    assert!(rel(c, exact) < 1e-6, "{s:?} {p:?} {top}: {}", rel(c, exact));
                }
            }
        }
    }
}
