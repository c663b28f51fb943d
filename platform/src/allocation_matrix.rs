//! The allocation matrix J of (7b), its normalised form J* of (11c), and condition numbers.

use nalgebra::{DMatrix, SMatrix, Vector2};

use crate::Geometry;

/// J: 3 × 6, mapping ᴮf_c = [f_A sφ_A, f_A cφ_A, f_B sφ_B, …] (7c) to q_c = [f_x, f_y, n_z].
pub type AllocationMatrix = SMatrix<f64, 3, 6>;

/// Body-frame force of a jet of thrust `thrust_n` at azimuth `jet_azimuth` (7c): the paper's
/// columns of J give (f sin φ, −f cos φ), so φ = 0 pushes along −y_b and φ = π/2 along +x_b.
pub fn jet_force_body(thrust_n: f64, jet_azimuth: f64) -> Vector2<f64> {
    let (s, c) = jet_azimuth.sin_cos();
    Vector2::new(thrust_n * s, -thrust_n * c)
}

/// J of (7b), built from the cylinder positions s_i/G: for jet i the f sin φ column is
/// [1, 0, −s_y] and the f cos φ column is [0, −1, −s_x].
pub fn allocation_matrix(geometry: &Geometry) -> AllocationMatrix {
    let mut j = AllocationMatrix::zeros();
    for (i, s) in geometry.cylinder_positions.iter().enumerate() {
        j[(0, 2 * i)] = 1.0;
        j[(2, 2 * i)] = -s.y;
        j[(1, 2 * i + 1)] = -1.0;
        j[(2, 2 * i + 1)] = -s.x;
    }
    j
}

/// J* of (11c): the torque row of J divided by d_V (11d).
pub fn normalized_allocation_matrix(geometry: &Geometry) -> AllocationMatrix {
    let mut j = allocation_matrix(geometry);
    for c in 0..6 {
        j[(2, c)] /= geometry.d_v;
    }
    j
}

/// Ratio of the largest to the smallest singular value.
pub fn condition_number<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> f64 {
    let sv = DMatrix::from_column_slice(R, C, m.as_slice()).singular_values();
    sv.max() / sv.min()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::PlatformParams;

    #[test]
    fn j_matches_7b_at_the_centroid() {
        let g = Geometry::paper();
        let j = allocation_matrix(&g);
        let (d_ad, d_ae, d_bf, l_bc) = (g.d_ad, g.d_ae, g.d_bf, 35.0);
        #[rustfmt::skip]
        let expected = AllocationMatrix::from_column_slice(&[
            1.0, 0.0, -(d_bf - l_bc / 2.0),
            0.0, -1.0, -d_ae,
            1.0, 0.0, -d_bf,
            0.0, -1.0, d_ad - d_ae,
            1.0, 0.0, l_bc - d_bf,
            0.0, -1.0, d_ad - d_ae,
        ]);
        assert!((j - expected).norm() < 1e-12);
    }

    #[test]
    fn j_gives_force_and_torque_of_each_jet() {
        // n_z = s × f for each jet: J agrees with the mechanics, not only with (7b) as typed.
        let g = Geometry::paper();
        let j = allocation_matrix(&g);
        for (i, s) in g.cylinder_positions.iter().enumerate() {
            let (f, phi) = (1000.0, 0.7 + i as f64);
            let mut fc = nalgebra::SVector::<f64, 6>::zeros();
            fc[2 * i] = f * phi.sin();
            fc[2 * i + 1] = f * phi.cos();
            let q = j * fc;
            let force = jet_force_body(f, phi);
            assert!((q.xy() - force).norm() < 1e-9);
            assert!((q.z - (s.x * force.y - s.y * force.x)).abs() < 1e-9);
        }
    }

    #[test]
    fn paper_singular_values_and_condition_number() {
        let g = Geometry::paper();
        let js = normalized_allocation_matrix(&g);
        let mut sv: Vec<f64> = DMatrix::from_column_slice(3, 6, js.as_slice())
            .singular_values()
            .iter()
            .copied()
            .collect();
        sv.sort_by(f64::total_cmp);
        assert!((sv[0] - 1.09688).abs() < 5e-6, "σ_min = {}", sv[0]);
        assert!((sv[1] - 3f64.sqrt()).abs() < 1e-9 && (sv[2] - 3f64.sqrt()).abs() < 1e-9);
        let k = condition_number(&js);
        assert!((k - 1.579072).abs() < 5e-7, "cond(J*) = {k}");
        // The paper's text names J*J*ᵀ; its number is cond(J*), and cond(J*J*ᵀ) = cond(J*)².
        let kk = condition_number(&(js * js.transpose()));
        assert!((kk - 2.4935).abs() < 5e-4, "cond(J*J*ᵀ) = {kk}");
    }

    #[test]
    fn condition_number_is_smallest_at_the_centroid() {
        // Fig. 5: over a grid of CM positions inside the triangle, cond(J*) is least at (9).
        let centroid = condition_number(&normalized_allocation_matrix(&Geometry::paper()));
        let d_ad = Geometry::paper().d_ad;
        let mut worst_margin = f64::INFINITY;
        for i in 1..40 {
            for j in -19..=19 {
                let d_ae = d_ad * i as f64 / 40.0;
                let d_bf = 17.5 + 17.5 * d_ae / d_ad * j as f64 / 20.0;
                if (d_ae - 2.0 * d_ad / 3.0).abs() < 1e-9 && j == 0 {
                    continue;
                }
                let p = PlatformParams {
                    d_ae_m: Some(d_ae),
                    d_bf_m: Some(d_bf),
                    ..Default::default()
                };
                let k =
                    condition_number(&normalized_allocation_matrix(&Geometry::new(&p).unwrap()));
                assert!(
                    k > centroid,
                    "cond {k} at d_AE={d_ae}, d_BF={d_bf} ≤ centroid {centroid}"
                );
                worst_margin = worst_margin.min(k - centroid);
            }
        }
        assert!(worst_margin > 0.0);
    }
}
