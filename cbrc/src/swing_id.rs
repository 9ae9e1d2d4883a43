//! Identification of a swing mode's frequency and damping from a free-swing record: a
//! nonlinear least-squares fit of a damped sinusoid by variable projection.
//!
//! # Model
//! `y(t) = c₀ + c₁ τ + e^{−σ t'} (a cos ω t' + b sin ω t') [+ e^{−2σ t'} (p cos 2ω t' + q sin 2ω t')]`
//! with `t' = t − t₀` (the record's start), `τ` the time normalized to `[−1, 1]` (a slow drift of
//! a load cell's offset), and, optionally, the second harmonic: a load cell sees the tension
//! change of a swing to first order and its centripetal part (`∝ φ̇²`, `φ²`) at twice the
//! frequency and twice the decay rate.
//!
//! # Method
//! For fixed `(ω, σ)` the model is linear in the amplitudes `(c₀, c₁, a, b[, p, q])`, solved by
//! linear least squares (normal equations, Gaussian elimination with partial pivoting); the
//! remaining residual `r(ω, σ)` is minimized over the two nonlinear parameters: a scan of `ω`
//! at `σ = 0` over `[0.5, 1.6] ×` the predicted frequency (the periodogram's peak: the fit of
//! one sinusoid), then the simplex method (Nelder–Mead) in `(ω, σ)` from there. The undamped
//! natural frequency and damping ratio follow as `ω₀ = √(ω² + σ²)`, `ζ = σ / ω₀`.
//!
//! The fit is checked against independent computations in the tests: zero crossings (the
//! period) and the logarithmic decrement of successive peaks of a clean record.

use thiserror::Error;

/// A fitted swing mode.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ModeFit {
    /// Undamped natural frequency `ω₀ / 2π` (Hz).
    pub frequency_hz: f64,
    /// Damped frequency `ω / 2π` (Hz).
    pub damped_frequency_hz: f64,
    /// Damping ratio `ζ`.
    pub damping_ratio: f64,
    /// Amplitude of the fundamental at the record's start (the signal's unit).
    pub amplitude: f64,
    /// RMS of the residual (the signal's unit).
    pub rms_residual: f64,
    /// Fraction of the signal's variance the model explains.
    pub r_squared: f64,
    /// Signal-to-noise ratio of the fundamental: its amplitude over the residual's RMS, times
    /// `√(N_eff / 2)` with `N_eff` the samples weighted by the decay (the matched filter's SNR).
    pub snr: f64,
    /// Samples used.
    pub samples: usize,
    /// Length of the record (s).
    pub duration_s: f64,
}

/// Why a record cannot be fitted.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum IdError {
    /// Too short.
    #[error(
        "the record has {} over {duration_s:.2} s: a fit needs at least 50 samples and 5 periods of the predicted \
         {predicted_hz:.3} Hz ({needed_s:.1} s)",
        cbrc_model::num::count(*.samples, "sample")
    )]
    TooShort {
        /// Samples.
        samples: usize,
        /// Duration (s).
        duration_s: f64,
        /// Predicted frequency (Hz).
        predicted_hz: f64,
        /// Duration needed (s).
        needed_s: f64,
    },
    /// A value that is not a number, or times not increasing.
    #[error("the record is not a time series: {0}")]
    Invalid(String),
    /// The fitted swing is not above the noise: no free swing in the record.
    #[error("no free swing found: the fitted swing's signal-to-noise ratio is {snr:.1} (at least {MIN_SNR} needed; the whole fit, offset and trend included, explains {r2_pct:.0} % of the variance); swing the load harder and record it at rest")]
    NoSwing {
        /// The SNR found.
        snr: f64,
        /// Explained variance (%).
        r2_pct: f64,
    },
}

/// Smallest matched-filter SNR of an accepted fit. The largest of the scanned frequencies
/// of pure noise has an SNR of about √(2 ln M) ≈ 3.5 for M ≈ 500 scanned lines; 10 leaves no
/// doubt that a swing is there.
pub const MIN_SNR: f64 = 10.0;

/// Solves `A x = b` (n ≤ 8) by Gaussian elimination with partial pivoting; `None` if singular.
// Index loops are the clearest form of the elimination.
#[allow(clippy::needless_range_loop)]
fn solve(mut a: [[f64; 8]; 8], mut b: [f64; 8], n: usize) -> Option<[f64; 8]> {
    for col in 0..n {
        let piv = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-300 {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for row in col + 1..n {
            let f = a[row][col] / a[col][col];
            for k in col..n {
                a[row][k] -= f * a[col][k];
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 8];
    for row in (0..n).rev() {
        let s: f64 = (row + 1..n).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

struct Problem<'a> {
    t: &'a [f64],
    y: &'a [f64],
    harmonic: bool,
    t0: f64,
    half: f64,
}

impl Problem<'_> {
    fn basis(&self, t: f64, w: f64, s: f64, out: &mut [f64; 8]) -> usize {
        let tp = t - self.t0;
        let e = (-s * tp).exp();
        let (sn, cs) = (w * tp).sin_cos();
        out[0] = 1.0;
        out[1] = (tp - self.half) / self.half;
        out[2] = e * cs;
        out[3] = e * sn;
        if self.harmonic {
            let e2 = e * e;
            out[4] = e2 * (cs * cs - sn * sn);
            out[5] = e2 * (2.0 * sn * cs);
            6
        } else {
            4
        }
    }

    /// Residual sum of squares and the amplitudes at `(ω, σ)`.
    #[allow(clippy::needless_range_loop)]
    fn residual(&self, w: f64, s: f64) -> (f64, [f64; 8]) {
        let mut ata = [[0.0; 8]; 8];
        let mut atb = [0.0; 8];
        let mut phi = [0.0; 8];
        let mut n = 4;
        for (&t, &y) in self.t.iter().zip(self.y) {
            n = self.basis(t, w, s, &mut phi);
            for i in 0..n {
                atb[i] += phi[i] * y;
                for j in i..n {
                    ata[i][j] += phi[i] * phi[j];
                }
            }
        }
        for i in 0..n {
            for j in 0..i {
                ata[i][j] = ata[j][i];
            }
        }
        let Some(x) = solve(ata, atb, n) else { return (f64::INFINITY, [0.0; 8]) };
        let mut rss = 0.0;
        for (&t, &y) in self.t.iter().zip(self.y) {
            self.basis(t, w, s, &mut phi);
            let m: f64 = (0..n).map(|i| phi[i] * x[i]).sum();
            rss += (y - m) * (y - m);
        }
        (rss, x)
    }
}

/// Fits a damped sinusoid near `predicted_hz` to `(t_s, y)`; `harmonic` adds the second
/// harmonic (for load-cell tensions).
pub fn fit_damped_sinusoid(t_s: &[f64], y: &[f64], predicted_hz: f64, harmonic: bool) -> Result<ModeFit, IdError> {
    if t_s.len() != y.len() {
        return Err(IdError::Invalid(format!("{} times but {} values", t_s.len(), y.len())));
    }
    if !(predicted_hz.is_finite() && predicted_hz > 0.0) {
        return Err(IdError::Invalid(format!("predicted frequency {predicted_hz} Hz")));
    }
    if let Some(i) = (0..y.len()).find(|&i| !(y[i].is_finite() && t_s[i].is_finite())) {
        return Err(IdError::Invalid(format!("sample {i} is not a finite number")));
    }
    if let Some(i) = (1..t_s.len()).find(|&i| t_s[i] <= t_s[i - 1]) {
        return Err(IdError::Invalid(format!("time of sample {i} does not increase")));
    }
    let duration_s = if t_s.is_empty() { 0.0 } else { t_s[t_s.len() - 1] - t_s[0] };
    let needed_s = 5.0 / predicted_hz;
    if t_s.len() < 50 || duration_s < needed_s {
        return Err(IdError::TooShort { samples: t_s.len(), duration_s, predicted_hz, needed_s });
    }
    let p = Problem { t: t_s, y, harmonic, t0: t_s[0], half: 0.5 * duration_s };
    let w_pred = std::f64::consts::TAU * predicted_hz;
    // Scan: the resolution is a fraction of the spectral line width 2π / duration.
    let dw = (std::f64::consts::TAU / duration_s) / 8.0;
    let (mut best_w, mut best_r) = (w_pred, f64::INFINITY);
    let mut w = 0.5 * w_pred;
    while w <= 1.6 * w_pred {
        let (r, _) = p.residual(w, 0.0);
        if r < best_r {
            (best_w, best_r) = (w, r);
        }
        w += dw;
    }
    // Nelder–Mead in (ω, σ).
    // The search stays in the scanned band and at damping ratios in (-0.5, 0.5).
    let f = |v: [f64; 2]| {
        if v[0] < 0.5 * w_pred || v[0] > 1.6 * w_pred || v[1].abs() > 0.5 * v[0] {
            f64::INFINITY
        } else {
            p.residual(v[0], v[1]).0
        }
    };
    let mut simplex = [[best_w, 0.0], [best_w + dw, 0.0], [best_w, 0.02 * best_w]];
    let mut fs = simplex.map(f);
    for _ in 0..400 {
        let mut idx = [0usize, 1, 2];
        idx.sort_by(|&a, &b| fs[a].total_cmp(&fs[b]));
        simplex = idx.map(|i| simplex[i]);
        fs = idx.map(|i| fs[i]);
        let spread = (simplex[2][0] - simplex[0][0]).abs().max((simplex[1][0] - simplex[0][0]).abs())
            + (simplex[2][1] - simplex[0][1]).abs().max((simplex[1][1] - simplex[0][1]).abs());
        if spread < 1e-9 * best_w {
            break;
        }
        let c = [(simplex[0][0] + simplex[1][0]) / 2.0, (simplex[0][1] + simplex[1][1]) / 2.0];
        let at = |k: f64| [c[0] + k * (simplex[2][0] - c[0]), c[1] + k * (simplex[2][1] - c[1])];
        let r = at(-1.0);
        let fr = f(r);
        if fr < fs[0] {
            let e = at(-2.0);
            let fe = f(e);
            (simplex[2], fs[2]) = if fe < fr { (e, fe) } else { (r, fr) };
        } else if fr < fs[1] {
            (simplex[2], fs[2]) = (r, fr);
        } else {
            let k = if fr < fs[2] { -0.5 } else { 0.5 };
            let cc = at(k);
            let fc = f(cc);
            if fc < fs[2].min(fr) {
                (simplex[2], fs[2]) = (cc, fc);
            } else {
                for i in 1..3 {
                    simplex[i] = [
                        simplex[0][0] + 0.5 * (simplex[i][0] - simplex[0][0]),
                        simplex[0][1] + 0.5 * (simplex[i][1] - simplex[0][1]),
                    ];
                    fs[i] = f(simplex[i]);
                }
            }
        }
    }
    let i = (0..3).min_by(|&a, &b| fs[a].total_cmp(&fs[b])).unwrap_or(0);
    let [w, s] = simplex[i];
    let (rss, x) = p.residual(w, s);
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let tss: f64 = y.iter().map(|v| (v - mean) * (v - mean)).sum();
    let r_squared = if tss > 0.0 { 1.0 - rss / tss } else { 0.0 };
    let amplitude = x[2].hypot(x[3]);
    let rms_residual = (rss / y.len() as f64).sqrt();
    // Samples weighted by the squared decay: N (1 − e^{−2σT}) / (2σT).
    let decay = 2.0 * s * duration_s;
    let n_eff = y.len() as f64 * if decay.abs() > 1e-9 { (1.0 - (-decay).exp()) / decay } else { 1.0 };
    let snr = amplitude * (n_eff.max(0.0) / 2.0).sqrt() / rms_residual.max(1e-300);
    if snr.is_nan() || snr < MIN_SNR {
        return Err(IdError::NoSwing { snr, r2_pct: 100.0 * r_squared.max(0.0) });
    }
    let w0 = w.hypot(s);
    Ok(ModeFit {
        frequency_hz: w0 / std::f64::consts::TAU,
        damped_frequency_hz: w / std::f64::consts::TAU,
        damping_ratio: s / w0,
        amplitude,
        rms_residual,
        r_squared,
        snr,
        samples: y.len(),
        duration_s,
    })
}

/// Independent estimates of a clean record: the damped frequency from the mean spacing of
/// upward zero crossings (linearly interpolated) and the damping ratio from the logarithmic
/// decrement of successive positive peaks, `δ = ln(A_k / A_{k+n}) / n`, `ζ = δ / √(4π² + δ²)`.
/// The tests' independent check of the fit.
#[cfg(test)]
pub fn zero_crossing_estimate(t_s: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let mean = y.iter().sum::<f64>() / y.len().max(1) as f64;
    let mut ups = Vec::new();
    for i in 1..y.len() {
        let (a, b) = (y[i - 1] - mean, y[i] - mean);
        if a < 0.0 && b >= 0.0 {
            ups.push(t_s[i - 1] + (t_s[i] - t_s[i - 1]) * (-a) / (b - a));
        }
    }
    if ups.len() < 3 {
        return None;
    }
    let period = (ups[ups.len() - 1] - ups[0]) / (ups.len() - 1) as f64;
    // Peaks between successive crossings.
    let mut peaks = Vec::new();
    for w in ups.windows(2) {
        let m = t_s
            .iter()
            .zip(y)
            .filter(|(t, _)| **t >= w[0] && **t < w[1])
            .map(|(_, v)| v - mean)
            .fold(f64::NEG_INFINITY, f64::max);
        peaks.push(m);
    }
    let n = peaks.len() - 1;
    if n < 1 || !(peaks[0] > 0.0 && peaks[n] > 0.0) {
        return None;
    }
    let delta = (peaks[0] / peaks[n]).ln() / n as f64;
    let zeta = delta / (4.0 * std::f64::consts::PI.powi(2) + delta * delta).sqrt();
    Some((1.0 / period, zeta))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signal(f0: f64, zeta: f64, harmonic: f64, noise: f64, n: usize, dt: f64) -> (Vec<f64>, Vec<f64>) {
        let w0 = std::f64::consts::TAU * f0;
        let s = zeta * w0;
        let w = w0 * (1.0 - zeta * zeta).sqrt();
        let mut state = 12345u64;
        let mut rnd = || {
            // A deterministic uniform noise in [-1, 1].
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let t: Vec<f64> = (0..n).map(|i| 3.0 + i as f64 * dt).collect();
        let y = t
            .iter()
            .map(|&t| {
                let tp = t - 3.0;
                4.0 + 0.7 * (-s * tp).exp() * (w * tp + 0.4).cos()
                    + harmonic * (-2.0 * s * tp).exp() * (2.0 * w * tp + 1.0).cos()
                    + noise * rnd()
            })
            .collect();
        (t, y)
    }

    #[test]
    fn recovers_a_known_damped_sinusoid() {
        let (t, y) = signal(0.705, 0.02, 0.0, 0.0, 2400, 1.0 / 80.0);
        let fit = fit_damped_sinusoid(&t, &y, 0.68, false).unwrap();
        assert!((fit.frequency_hz / 0.705 - 1.0).abs() < 1e-6, "{fit:?}");
        assert!((fit.damping_ratio / 0.02 - 1.0).abs() < 1e-4, "{fit:?}");
        assert!((fit.amplitude - 0.7).abs() < 1e-6);
        // With noise and a second harmonic (a load cell's tension).
        let (t, y) = signal(0.705, 0.005, 0.2, 0.2, 2400, 1.0 / 80.0);
        let fit = fit_damped_sinusoid(&t, &y, 0.75, true).unwrap();
        assert!((fit.frequency_hz / 0.705 - 1.0).abs() < 2e-3, "{fit:?}");
        assert!((fit.damping_ratio / 0.005 - 1.0).abs() < 0.2, "{fit:?}");
    }

    #[test]
    fn agrees_with_zero_crossings_and_the_log_decrement() {
        let (t, y) = signal(1.1, 0.01, 0.0, 0.0, 30_000, 1e-3);
        let fit = fit_damped_sinusoid(&t, &y, 1.0, false).unwrap();
        let (fd, zeta) = zero_crossing_estimate(&t, &y).unwrap();
        assert!((fit.damped_frequency_hz / fd - 1.0).abs() < 1e-3, "{fit:?} vs {fd}");
        assert!((fit.damping_ratio / zeta - 1.0).abs() < 0.02, "{fit:?} vs {zeta}");
    }

    #[test]
    fn bad_records_are_refused() {
        let (t, y) = signal(0.7, 0.01, 0.0, 0.0, 40, 0.1);
        assert!(matches!(fit_damped_sinusoid(&t, &y, 0.7, false), Err(IdError::TooShort { .. })));
        let (t, _) = signal(0.7, 0.01, 0.0, 0.0, 2000, 0.01);
        let mut state = 99u64;
        let flat: Vec<f64> = (0..t.len())
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (state >> 11) as f64 / (1u64 << 53) as f64
            })
            .collect();
        let e = fit_damped_sinusoid(&t, &flat, 0.7, false).unwrap_err();
        assert!(matches!(e, IdError::NoSwing { .. }), "{e}");
        let mut y = vec![0.0; t.len()];
        y[5] = f64::NAN;
        assert!(fit_damped_sinusoid(&t, &y, 0.7, false).unwrap_err().to_string().contains("sample 5"));
    }
}
