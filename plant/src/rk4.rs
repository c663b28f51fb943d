//! Classic fixed-step fourth-order Runge–Kutta on a fixed-size state. Knows nothing of boats.

/// One RK4 step of ẋ = f(t, x) from (t, x) over h.
pub fn rk4_step<const N: usize>(
    mut f: impl FnMut(f64, &[f64; N]) -> [f64; N],
    t: f64,
    x: &[f64; N],
    h: f64,
) -> [f64; N] {
    let add = |x: &[f64; N], k: &[f64; N], s: f64| -> [f64; N] {
        let mut out = *x;
        for i in 0..N {
            out[i] += s * k[i];
        }
        out
    };
    let k1 = f(t, x);
    let k2 = f(t + 0.5 * h, &add(x, &k1, 0.5 * h));
    let k3 = f(t + 0.5 * h, &add(x, &k2, 0.5 * h));
    let k4 = f(t + h, &add(x, &k3, h));
    let mut out = *x;
    for i in 0..N {
        out[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_harmonic_oscillator_fourth_order() {
        // x'' = −x from (1, 0): error over one period shrinks ~16× when h halves.
        let err = |h: f64| {
            let n = (std::f64::consts::TAU / h).round() as usize;
            let mut x = [1.0, 0.0];
            for i in 0..n {
                x = rk4_step(|_, s| [s[1], -s[0]], i as f64 * h, &x, h);
            }
            ((x[0] - (n as f64 * h).cos()).powi(2) + (x[1] + (n as f64 * h).sin()).powi(2)).sqrt()
        };
        let ratio = err(0.1) / err(0.05);
        assert!((12.0..20.0).contains(&ratio), "ratio {ratio}");
    }
}
