//! Load cells read by an HX711 through an OpenScale-like board (DESIGN §1, NOTES).
//!
//! Each HX711 conversion integrates the cable's tension over its conversion period (100 ms
//! at 10 SPS, 12.5 ms at 80 SPS; the sigma-delta converter averages), is scaled by
//! `1 + gain_error`, shifted by `offset_n`, gets white Gaussian noise of `noise_sigma_n`
//! and is quantized to whole counts of `lsb_n` (24-bit signed, saturating). The board then
//! averages `averaging_n` conversions ([`AveragingMode`]). Conversion boundaries fall on
//! the physics sub-steps: a sub-step's tension counts towards the conversion in which the
//! sub-step ends (at 0.1 ms sub-steps that is 1 % of an 80 SPS conversion at most).
//! Timestamps are the end of the conversion that completed the output, in nanoseconds of
//! simulated time (the plant's `CLOCK_MONOTONIC` stand-in, starting at 0).

use super::params::{AveragingMode, CableId, LoadCellParams};
use super::rng::Rng;

/// One output of a load cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadCellSample {
    /// End of the conversion that completed this output (ns of simulated time).
    pub t_ns: u64,
    /// Index of the cell in [`crate::plant::PlantParams::load_cells`].
    pub cell: usize,
    /// The cable measured.
    pub cable: CableId,
    /// The board's reading (N): the averaged counts times `lsb_n`, gain, offset and noise included.
    pub value_n: f64,
    /// The averaged raw count, truncated towards zero as the board's integer division does.
    pub raw_counts: i64,
}

/// Largest magnitude of a 24-bit signed count.
const COUNT_MAX: i64 = (1 << 23) - 1;

/// The state of one load cell.
#[derive(Debug, Clone)]
pub(crate) struct LoadCell {
    params: LoadCellParams,
    index: usize,
    cable_index: usize,
    period_ns: u64,
    /// End of the conversion in progress (ns).
    next_end_ns: u64,
    /// ∫ tension dt over the conversion in progress (N·s) and its duration (s).
    integral_n_s: f64,
    duration_s: f64,
    /// Raw counts of the conversions being averaged (ring for the moving average).
    window: Vec<i64>,
    filled: usize,
    rng: Rng,
}

impl LoadCell {
    /// A cell at simulated time `t0_ns`, its noise from `(seed, stream = 1000 + index)`.
    pub fn new(params: &LoadCellParams, index: usize, seed: u64, t0_ns: u64) -> Self {
        let period_ns = params.rate.period_ns();
        let phase_ns = (params.phase_s * 1e9).round() as u64 % period_ns;
        let first = if phase_ns == 0 { period_ns } else { phase_ns };
        Self {
            params: params.clone(),
            index,
            cable_index: params.cable.index(),
            period_ns,
            next_end_ns: t0_ns + first,
            integral_n_s: 0.0,
            duration_s: 0.0,
            window: Vec::with_capacity(params.averaging_n as usize),
            filled: 0,
            rng: Rng::new(seed, 1000 + index as u64),
        }
    }

    /// Accounts a sub-step of `dt_s` ending at `t_end_ns` over which the six tensions were
    /// `tensions_n`; pushes any completed output onto `out`.
    #[inline]
    pub fn advance(&mut self, t_end_ns: u64, dt_s: f64, tensions_n: &[f64; 6], out: &mut Vec<LoadCellSample>) {
        self.integral_n_s += tensions_n[self.cable_index] * dt_s;
        self.duration_s += dt_s;
        if t_end_ns >= self.next_end_ns {
            self.finish_conversion(out);
        }
    }

    fn finish_conversion(&mut self, out: &mut Vec<LoadCellSample>) {
        let p = &self.params;
        let mean = if self.duration_s > 0.0 { self.integral_n_s / self.duration_s } else { 0.0 };
        let reading = mean * (1.0 + p.gain_error) + p.offset_n + p.noise_sigma_n * self.rng.normal();
        let counts = (reading / p.lsb_n).round().clamp(-(COUNT_MAX as f64), COUNT_MAX as f64) as i64;
        let t_ns = self.next_end_ns;
        self.next_end_ns += self.period_ns;
        self.integral_n_s = 0.0;
        self.duration_s = 0.0;
        let n = p.averaging_n as usize;
        match p.averaging {
            AveragingMode::Block => {
                self.window.push(counts);
                if self.window.len() == n {
                    let sum: i64 = self.window.iter().sum();
                    self.window.clear();
                    out.push(self.sample(t_ns, sum, n));
                }
            }
            AveragingMode::Moving => {
                if self.window.len() < n {
                    self.window.push(counts);
                } else {
                    self.window[self.filled % n] = counts;
                }
                self.filled += 1;
                let sum: i64 = self.window.iter().sum();
                out.push(self.sample(t_ns, sum, self.window.len()));
            }
        }
    }

    fn sample(&self, t_ns: u64, sum: i64, n: usize) -> LoadCellSample {
        LoadCellSample {
            t_ns,
            cell: self.index,
            cable: self.params.cable,
            value_n: sum as f64 / n as f64 * self.params.lsb_n,
            raw_counts: sum / n as i64,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::params::Hx711Rate;

    fn run(p: &LoadCellParams, tension: impl Fn(f64) -> f64, seconds: f64) -> Vec<LoadCellSample> {
        let mut c = LoadCell::new(p, 0, 42, 0);
        let mut out = Vec::new();
        let dt_ns = 100_000u64;
        let steps = (seconds * 1e9 / dt_ns as f64).round() as u64;
        for k in 1..=steps {
            let t = k * dt_ns;
            let mut ten = [0.0; 6];
            ten[p.cable.index()] = tension((t as f64 - 0.5 * dt_ns as f64) * 1e-9);
            c.advance(t, dt_ns as f64 * 1e-9, &ten, &mut out);
        }
        out
    }

    fn quiet(cable: CableId) -> LoadCellParams {
        LoadCellParams { noise_sigma_n: 0.0, lsb_n: 1e-6, ..LoadCellParams::on(cable) }
    }

    #[test]
    fn rates_timestamps_and_block_averaging() {
        let cable = CableId { module: 3, cable: 2 };
        let s = run(&quiet(cable), |_| 2.5, 2.0);
        // 10 SPS, blocks of 4: one output per 0.4 s.
        assert_eq!(s.len(), 5);
        for (k, x) in s.iter().enumerate() {
            assert_eq!(x.t_ns, 400_000_000 * (k as u64 + 1));
            assert!((x.value_n - 2.5).abs() < 1e-6, "{x:?}");
            assert_eq!(x.raw_counts, 2_500_000);
            assert_eq!(x.cable, cable);
        }
        let p80 = LoadCellParams { rate: Hx711Rate::Sps80, averaging: AveragingMode::Moving, ..quiet(cable) };
        let s = run(&p80, |_| 1.0, 1.0);
        assert_eq!(s.len(), 80);
        assert_eq!(s[0].t_ns, 12_500_000);
    }

    #[test]
    fn conversion_integrates_the_tension() {
        // A 1 Hz sine of amplitude 1 N around 3 N, block of 1 at 10 SPS: each conversion is the
        // mean over its 100 ms, i.e. the sine's integral, not a point sample.
        let p = LoadCellParams { averaging_n: 1, ..quiet(CableId { module: 1, cable: 1 }) };
        let w = std::f64::consts::TAU;
        let s = run(&p, |t| 3.0 + (w * t).sin(), 1.0);
        for (k, x) in s.iter().enumerate() {
            let (a, b) = (0.1 * k as f64, 0.1 * (k + 1) as f64);
            let mean = 3.0 + ((w * a).cos() - (w * b).cos()) / (w * 0.1);
            assert!((x.value_n - mean).abs() < 2e-5, "{k}: {} vs {mean}", x.value_n);
        }
    }

    #[test]
    fn gain_offset_quantization_and_noise() {
        let cable = CableId { module: 1, cable: 2 };
        let p = LoadCellParams { gain_error: 0.02, offset_n: -0.3, lsb_n: 0.01, ..quiet(cable) };
        let s = run(&p, |_| 4.0, 1.0);
        for x in &s {
            assert!((x.value_n - (4.0 * 1.02 - 0.3)).abs() < 0.005 + 1e-12, "{x:?}");
            assert!(((x.value_n / 0.01) - (x.value_n / 0.01).round()).abs() < 1e-9);
        }
        // Noise: σ of one conversion 0.1 N, block of 4 → σ of the output 0.05 N.
        let p = LoadCellParams { noise_sigma_n: 0.1, lsb_n: 1e-6, ..LoadCellParams::on(cable) };
        let s = run(&p, |_| 4.0, 400.0);
        let n = s.len() as f64;
        let m = s.iter().map(|x| x.value_n).sum::<f64>() / n;
        let sd = (s.iter().map(|x| (x.value_n - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        assert!((m - 4.0).abs() < 0.01 && (sd - 0.05).abs() < 0.005, "mean {m} sd {sd} over {n}");
    }

    #[test]
    fn saturates_at_24_bits() {
        let p = LoadCellParams { lsb_n: 1e-6, averaging_n: 1, ..quiet(CableId { module: 1, cable: 1 }) };
        let s = run(&p, |_| 100.0, 0.2);
        assert!(s.iter().all(|x| x.raw_counts == COUNT_MAX));
    }
}
