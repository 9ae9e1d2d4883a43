//! Scores of a simulated move, with the one definition of residual swing used everywhere.

/// Length of the observation window after the commanded motion ends (s).
pub const RESIDUAL_WINDOW_S: f64 = 5.0;

/// **Residual swing** (m): the peak horizontal distance `√((x − x_r)² + (y − y_r)²)` of the
/// load from its rest point `rest_xy_m` over the [`RESIDUAL_WINDOW_S`] seconds after the
/// commanded motion ends at `motion_end_s`, i.e. over samples with
/// `motion_end_s < t ≤ motion_end_s + 5 s`. `samples` are `(t_s, [x_m, y_m])` of the load.
/// Zero when no sample falls in the window.
pub fn residual_swing_m(
    samples: impl IntoIterator<Item = (f64, [f64; 2])>,
    motion_end_s: f64,
    rest_xy_m: [f64; 2],
) -> f64 {
    let end = motion_end_s + RESIDUAL_WINDOW_S;
    samples
        .into_iter()
        .filter(|&(t, _)| t > motion_end_s && t <= end + 1e-12)
        .map(|(_, p)| (p[0] - rest_xy_m[0]).hypot(p[1] - rest_xy_m[1]))
        .fold(0.0, f64::max)
}

/// The swing magnitude reported as `max_swing_rad` (rad): `√(φ² + ψ²)` of the load's angle
/// `φ` about HMCM 3's pulley line and the frame's angle `ψ` about HMCM 1/2's (the load's
/// tilt from the vertical below its pivots, to first order).
pub fn swing_magnitude_rad(load_swing_rad: f64, frame_swing_rad: f64) -> f64 {
    load_swing_rad.hypot(frame_swing_rad)
}

/// What `cbrc sim --json` reports (all from the simulator's truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimMetrics {
    /// Duration of the commanded motion (s), without the observation window.
    pub duration_s: f64,
    /// Largest [`swing_magnitude_rad`] over the whole run (rad).
    pub max_swing_rad: f64,
    /// [`residual_swing_m`] (m).
    pub residual_swing_m: f64,
    /// Lowest tension of any of the six cables over every physics sub-step (N).
    pub min_tension_n: f64,
    /// Highest tension (N).
    pub max_tension_n: f64,
    /// Taut→slack transitions of any cable.
    pub slack_events: u64,
    /// Lost steps `[x, y]` at the end (motor steps, signed: positive when the rotor is behind).
    pub steps_lost: [i64; 2],
    /// Simulated time (s), motion and window.
    pub simulated_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn residual_swing_uses_only_the_window() {
        let s = vec![
            (0.5, [9.0, 9.0]),
            (1.0, [5.0, 5.0]),
            (1.5, [0.3, 0.4]),
            (3.0, [0.0, -0.2]),
            (6.0, [0.6, 0.8]),
            (6.5, [9.0, 0.0]),
        ];
        // Motion ends at 1.0: samples at 1.5, 3.0 and 6.0 count; 6.5 is past the window.
        assert!((residual_swing_m(s.clone(), 1.0, [0.0, 0.0]) - 1.0).abs() < 1e-15);
        assert!((residual_swing_m(s, 1.0, [0.3, 0.4]) - 0.3f64.hypot(0.6)).abs() < 1e-15);
        assert_eq!(residual_swing_m(Vec::new(), 1.0, [0.0, 0.0]), 0.0);
        assert!((swing_magnitude_rad(0.3, 0.4) - 0.5).abs() < 1e-15);
    }
}
