//! Commanded drum-angle trajectories for the simulator: parsed from CSV, or the naive
//! (unshaped) jerk-limited move of `cbrc sim --from/--to`.
//!
//! # CSV format
//! A header line naming the columns, then one knot a line; fields separated by commas,
//! surrounding spaces ignored, blank lines skipped, a UTF-8 byte-order mark before the header
//! accepted. Required columns: `t` (s), `alpha_x` and `alpha_y` (drum angles, rad). Optional:
//! the drum speeds `dalpha_x`, `dalpha_y` (rad/s) and accelerations `ddalpha_x`, `ddalpha_y`
//! (rad/s²), each pair complete or absent (accelerations only with speeds), as `cbrc plan
//! --trajectory-out` writes them; other columns are ignored. Time must increase strictly;
//! times are taken relative to the first knot. Between knots the angles are interpolated
//! ([`Interpolation`]): quintic Hermite (angle, speed and acceleration matched at both
//! knots) when the file has speeds and accelerations, cubic Hermite with speeds only,
//! linearly with angles only (so such a trajectory should be sampled at least at the control
//! rate). Every error names the line (1-based, counting the header and blank lines) and the
//! column.

use super::params::NaiveMoveLimits;
use crate::num::Num;
use std::fmt;
use thiserror::Error;

/// Errors of reading or building a trajectory.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TrajectoryError {
    /// No header line, or a header but no knots.
    #[error("the trajectory is empty: {what}")]
    Empty {
        /// What is missing.
        what: &'static str,
    },
    /// A required column is not in the header.
    #[error("line {line}: missing column {column:?} (the header must name t, alpha_x and alpha_y)")]
    MissingColumn {
        /// Line of the header.
        line: usize,
        /// The missing column.
        column: &'static str,
    },
    /// A required column appears twice in the header.
    #[error("line {line}: column {column:?} appears twice, at fields {first} and {second}")]
    DuplicateColumn {
        /// Line of the header.
        line: usize,
        /// The column.
        column: String,
        /// 1-based field of the first occurrence.
        first: usize,
        /// 1-based field of the second.
        second: usize,
    },
    /// A line with another number of fields than the header.
    #[error("line {line}: {found} fields, the header has {expected}")]
    FieldCount {
        /// The line.
        line: usize,
        /// Fields in the header.
        expected: usize,
        /// Fields on this line.
        found: usize,
    },
    /// A field that is not a number.
    #[error("line {line}, column {column:?} (field {field}): {text:?} is not a number")]
    BadNumber {
        /// The line.
        line: usize,
        /// The column's name.
        column: &'static str,
        /// 1-based field index.
        field: usize,
        /// The text found.
        text: String,
    },
    /// NaN or infinite.
    #[error("line {line}, column {column:?} (field {field}): {value} is not finite")]
    NotFinite {
        /// The line.
        line: usize,
        /// The column's name.
        column: &'static str,
        /// 1-based field index.
        field: usize,
        /// The value.
        value: f64,
    },
    /// Time not strictly increasing.
    #[error("line {line}, column \"t\": time {t_s} s does not increase (previous knot, line {previous_line}: {previous_t_s} s)")]
    NonMonotoneTime {
        /// The line.
        line: usize,
        /// Its time (s).
        t_s: f64,
        /// The previous knot's line.
        previous_line: usize,
        /// The previous time (s).
        previous_t_s: f64,
    },
    /// One column of an optional pair without the other, or accelerations without speeds.
    #[error(
        "line {line}: column {present:?} without column {missing:?} (the speeds dalpha_x, dalpha_y and the \
         accelerations ddalpha_x, ddalpha_y come in pairs, the accelerations only with the speeds)"
    )]
    UnpairedColumn {
        /// Line of the header.
        line: usize,
        /// The column found.
        present: &'static str,
        /// The column it needs.
        missing: &'static str,
    },
    /// An angle outside the range the plant accepts.
    #[error(
        "line {line}, column {column:?}: {} rad is outside the allowed drum angles [{}, {}] rad",
        Num(*.value),
        Num(*.min_rad),
        Num(*.max_rad)
    )]
    OutOfRange {
        /// The line (0 for a generated trajectory).
        line: usize,
        /// The column's name.
        column: &'static str,
        /// The value (rad).
        value: f64,
        /// Lowest allowed (rad).
        min_rad: f64,
        /// Highest allowed (rad).
        max_rad: f64,
    },
    /// Between two knots in range, the interpolated angle (Hermite, from the knots' speeds
    /// and accelerations) leaves the range the plant accepts.
    #[error(
        "between lines {line} and {next_line}, column {column:?}: the interpolated angle reaches {} rad at \
         t = {} s (the knots' speeds and accelerations make it overshoot), outside the allowed drum angles \
         [{}, {}] rad",
        Num(*.value),
        Num(*.t_s),
        Num(*.min_rad),
        Num(*.max_rad)
    )]
    InterpolatedOutOfRange {
        /// The line of the knot before.
        line: usize,
        /// The line of the knot after.
        next_line: usize,
        /// The angle's column.
        column: &'static str,
        /// Time of the value (s after the first knot).
        t_s: f64,
        /// The value (rad).
        value: f64,
        /// Lowest allowed (rad).
        min_rad: f64,
        /// Highest allowed (rad).
        max_rad: f64,
    },
    /// Bad limits or end points of a generated move.
    #[error("invalid move: {what} = {} ({allowed})", Num(*.value))]
    BadMove {
        /// Which quantity.
        what: &'static str,
        /// The value.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
}

/// How a [`Trajectory`] is interpolated between its knots.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// Linear in the angles (knots of angles only).
    Linear,
    /// Cubic Hermite: angle and speed matched at both knots (continuous speed).
    CubicHermite,
    /// Quintic Hermite: angle, speed and acceleration matched at both knots (continuous
    /// acceleration; exact for the planner's piecewise-cubic plans sampled on their grid), as
    /// the HAL interpolates the planner's knots.
    QuinticHermite,
}

/// A commanded trajectory of both drum angles: knots `(t, α_x, α_y)`, optionally with the
/// drum speeds and accelerations, interpolated between them as [`Interpolation`] says.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    t_s: Vec<f64>,
    alpha_rad: [Vec<f64>; 2],
    /// Speeds at the knots (rad/s), when given.
    dalpha_rad_s: Option<[Vec<f64>; 2]>,
    /// Accelerations at the knots (rad/s²), when given (only with the speeds).
    ddalpha_rad_s2: Option<[Vec<f64>; 2]>,
    lines: Vec<usize>,
}

/// The columns read: three required, then the optional speed and acceleration pairs.
const COLUMNS: [&str; 7] = ["t", "alpha_x", "alpha_y", "dalpha_x", "dalpha_y", "ddalpha_x", "ddalpha_y"];

/// Interior points per knot interval at which [`Trajectory::check_range`] checks a Hermite interpolant.
const RANGE_CHECK_POINTS: usize = 32;

impl Trajectory {
    /// Parses CSV text (see the module docs).
    pub fn from_csv(text: &str) -> Result<Self, TrajectoryError> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l)).filter(|(_, l)| !l.trim().is_empty());
        let (hline, header) = lines.next().ok_or(TrajectoryError::Empty { what: "no header line" })?;
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let mut idx: [Option<usize>; 7] = [None; 7];
        for (k, col) in COLUMNS.iter().enumerate() {
            let mut found = names.iter().enumerate().filter(|(_, n)| *n == col).map(|(i, _)| i);
            idx[k] = found.next();
            if idx[k].is_none() && k < 3 {
                return Err(TrajectoryError::MissingColumn { line: hline, column: col });
            }
            if let (Some(first), Some(second)) = (idx[k], found.next()) {
                return Err(TrajectoryError::DuplicateColumn {
                    line: hline,
                    column: col.to_string(),
                    first: first + 1,
                    second: second + 1,
                });
            }
        }
        // Optional pairs: both or neither; accelerations only with speeds.
        for (x, y, needs) in [(3, 4, None), (5, 6, Some(3))] {
            for (a, b) in [(x, y), (y, x)] {
                if idx[a].is_some() && idx[b].is_none() {
                    return Err(TrajectoryError::UnpairedColumn {
                        line: hline,
                        present: COLUMNS[a],
                        missing: COLUMNS[b],
                    });
                }
            }
            if let Some(n) = needs {
                if idx[x].is_some() && idx[n].is_none() {
                    return Err(TrajectoryError::UnpairedColumn {
                        line: hline,
                        present: COLUMNS[x],
                        missing: COLUMNS[n],
                    });
                }
            }
        }
        let mut cols: [Vec<f64>; 7] = Default::default();
        let mut src = Vec::new();
        for (line, l) in lines {
            let fields: Vec<&str> = l.split(',').map(str::trim).collect();
            if fields.len() != names.len() {
                return Err(TrajectoryError::FieldCount { line, expected: names.len(), found: fields.len() });
            }
            for (k, i) in idx.iter().enumerate() {
                let Some(i) = *i else { continue };
                let text = fields[i];
                let x: f64 = text.parse().map_err(|_| TrajectoryError::BadNumber {
                    line,
                    column: COLUMNS[k],
                    field: i + 1,
                    text: text.to_string(),
                })?;
                if !x.is_finite() {
                    return Err(TrajectoryError::NotFinite { line, column: COLUMNS[k], field: i + 1, value: x });
                }
                cols[k].push(x);
            }
            let t = &cols[0];
            if let (&[.., prev, now], Some(&pl)) = (t.as_slice(), src.last()) {
                if now <= prev {
                    return Err(TrajectoryError::NonMonotoneTime {
                        line,
                        t_s: now,
                        previous_line: pl,
                        previous_t_s: prev,
                    });
                }
            }
            src.push(line);
        }
        if src.is_empty() {
            return Err(TrajectoryError::Empty { what: "a header but no knots" });
        }
        let [mut t, ax, ay, vx, vy, acx, acy] = cols;
        let t0 = t[0];
        for x in &mut t {
            *x -= t0;
        }
        let dalpha_rad_s = idx[3].map(|_| [vx, vy]);
        let ddalpha_rad_s2 = idx[5].map(|_| [acx, acy]);
        Ok(Self { t_s: t, alpha_rad: [ax, ay], dalpha_rad_s, ddalpha_rad_s2, lines: src })
    }

    /// A trajectory from knots: times (s, strictly increasing, relative to the first) and
    /// both drum angles (rad), interpolated linearly. Errors report the knot index + 1 as the line.
    pub fn from_knots(t_s: Vec<f64>, alpha_x_rad: Vec<f64>, alpha_y_rad: Vec<f64>) -> Result<Self, TrajectoryError> {
        if t_s.is_empty() {
            return Err(TrajectoryError::Empty { what: "no knots" });
        }
        let n = t_s.len();
        for (found, _) in [(alpha_x_rad.len(), 0), (alpha_y_rad.len(), 1)] {
            if found != n {
                return Err(TrajectoryError::FieldCount { line: 0, expected: n, found });
            }
        }
        for i in 0..n {
            for (k, v) in [t_s[i], alpha_x_rad[i], alpha_y_rad[i]].into_iter().enumerate() {
                if !v.is_finite() {
                    return Err(TrajectoryError::NotFinite { line: i + 1, column: COLUMNS[k], field: k + 1, value: v });
                }
            }
            if i > 0 && t_s[i] <= t_s[i - 1] {
                return Err(TrajectoryError::NonMonotoneTime {
                    line: i + 1,
                    t_s: t_s[i],
                    previous_line: i,
                    previous_t_s: t_s[i - 1],
                });
            }
        }
        let t0 = t_s[0];
        Ok(Self {
            t_s: t_s.iter().map(|t| t - t0).collect(),
            alpha_rad: [alpha_x_rad, alpha_y_rad],
            dalpha_rad_s: None,
            ddalpha_rad_s2: None,
            lines: (1..=n).collect(),
        })
    }

    /// Duration from the first to the last knot (s).
    pub fn duration_s(&self) -> f64 {
        self.t_s.last().copied().unwrap_or(0.0)
    }

    /// The largest drum speed between two knots of each axis, `|Δα / Δt|` (rad/s: the chords',
    /// which the interpolant's peak is at least), and the longest knot interval (s).
    pub fn peak_chord_rates(&self) -> ([f64; 2], f64) {
        let mut peak = [0.0f64; 2];
        let mut longest = 0.0f64;
        for i in 1..self.t_s.len() {
            let dt = self.t_s[i] - self.t_s[i - 1];
            longest = longest.max(dt);
            for (a, p) in peak.iter_mut().enumerate() {
                *p = p.max(((self.alpha_rad[a][i] - self.alpha_rad[a][i - 1]) / dt).abs());
            }
        }
        (peak, longest)
    }

    /// Number of knots.
    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    /// Whether there are no knots (never true for a parsed trajectory).
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// How the angles are interpolated between the knots.
    pub fn interpolation(&self) -> Interpolation {
        match (&self.dalpha_rad_s, &self.ddalpha_rad_s2) {
            (None, _) => Interpolation::Linear,
            (Some(_), None) => Interpolation::CubicHermite,
            (Some(_), Some(_)) => Interpolation::QuinticHermite,
        }
    }

    /// The drum angles `[α_x, α_y]` (rad) at `t_s` after the first knot, interpolated between
    /// knots as [`Self::interpolation`] says, held before the first and after the last.
    pub fn sample(&self, t_s: f64) -> [f64; 2] {
        let t = &self.t_s;
        let i = t.partition_point(|&x| x <= t_s);
        if i == 0 {
            return [self.alpha_rad[0][0], self.alpha_rad[1][0]];
        }
        if i == t.len() {
            return [self.alpha_rad[0][i - 1], self.alpha_rad[1][i - 1]];
        }
        let f = (t_s - t[i - 1]) / (t[i] - t[i - 1]);
        [self.between(0, i - 1, f), self.between(1, i - 1, f)]
    }

    /// The angle of axis `a` at fraction `f` ∈ [0, 1] of the interval from knot `k` to `k + 1`.
    #[inline]
    fn between(&self, a: usize, k: usize, f: f64) -> f64 {
        let p = &self.alpha_rad[a];
        let (p0, p1) = (p[k], p[k + 1]);
        let Some(v) = &self.dalpha_rad_s else {
            return p0 + f * (p1 - p0);
        };
        let h = self.t_s[k + 1] - self.t_s[k];
        let (v0, v1) = (v[a][k] * h, v[a][k + 1] * h);
        let (f2, f3) = (f * f, f * f * f);
        match &self.ddalpha_rad_s2 {
            None => {
                // Cubic Hermite basis.
                let h01 = 3.0 * f2 - 2.0 * f3;
                p0 + (p1 - p0) * h01 + v0 * (f - 2.0 * f2 + f3) + v1 * (f3 - f2)
            }
            Some(acc) => {
                // Quintic Hermite basis (f⁴, f⁵ terms).
                let (a0, a1) = (acc[a][k] * h * h, acc[a][k + 1] * h * h);
                let (f4, f5) = (f3 * f, f3 * f2);
                let h5 = 10.0 * f3 - 15.0 * f4 + 6.0 * f5;
                let h1 = f - 6.0 * f3 + 8.0 * f4 - 3.0 * f5;
                let h4 = -4.0 * f3 + 7.0 * f4 - 3.0 * f5;
                let h2 = 0.5 * (f2 - 3.0 * f3 + 3.0 * f4 - f5);
                let h3 = 0.5 * (f3 - 2.0 * f4 + f5);
                p0 + (p1 - p0) * h5 + v0 * h1 + v1 * h4 + a0 * h2 + a1 * h3
            }
        }
    }

    /// Checks every angle of axis `axis` (0 = x, 1 = y) against `[min_rad, max_rad]`,
    /// naming the first offending line; with Hermite interpolation also the interpolated
    /// angle at 32 points inside each knot interval (where speeds and
    /// accelerations can make it overshoot the knots).
    pub fn check_range(&self, axis: usize, min_rad: f64, max_rad: f64) -> Result<(), TrajectoryError> {
        let a = axis.min(1);
        let column = COLUMNS[1 + a];
        let out = |v: f64| v < min_rad || v > max_rad;
        for (i, &v) in self.alpha_rad[a].iter().enumerate() {
            if out(v) {
                return Err(TrajectoryError::OutOfRange { line: self.lines[i], column, value: v, min_rad, max_rad });
            }
        }
        if self.interpolation() == Interpolation::Linear {
            return Ok(());
        }
        for k in 0..self.t_s.len().saturating_sub(1) {
            for j in 1..=RANGE_CHECK_POINTS {
                let f = j as f64 / (RANGE_CHECK_POINTS + 1) as f64;
                let v = self.between(a, k, f);
                if out(v) {
                    return Err(TrajectoryError::InterpolatedOutOfRange {
                        line: self.lines[k],
                        next_line: self.lines[k + 1],
                        column,
                        t_s: self.t_s[k] + f * (self.t_s[k + 1] - self.t_s[k]),
                        value: v,
                        min_rad,
                        max_rad,
                    });
                }
            }
        }
        Ok(())
    }
}

/// A symmetric jerk-limited rest-to-rest profile (double S: jerk ±j, acceleration ≤ a,
/// speed ≤ v), seven segments; optionally stretched in time to a longer duration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SCurve {
    start: f64,
    end: f64,
    /// Segment start times and states `(t, p, v, a)` relative to the start, with the jerk of each segment.
    seg_t: [f64; 8],
    seg_state: [[f64; 3]; 8],
    jerk: [f64; 7],
}

impl SCurve {
    /// The minimum-time profile from `start` to `end` (rad) within `limits`.
    pub fn new(start: f64, end: f64, limits: &NaiveMoveLimits) -> Result<Self, TrajectoryError> {
        for (what, v) in [("start", start), ("end", end)] {
            if !v.is_finite() {
                return Err(TrajectoryError::BadMove { what, value: v, allowed: "finite" });
            }
        }
        for (what, v) in [("v_max", limits.v_max_rad_s), ("a_max", limits.a_max_rad_s2), ("j_max", limits.j_max_rad_s3)]
        {
            if !(v.is_finite() && v > 0.0) {
                return Err(TrajectoryError::BadMove { what, value: v, allowed: "finite and > 0" });
            }
        }
        let dist = (end - start).abs();
        let (v, a, j) = (limits.v_max_rad_s, limits.a_max_rad_s2, limits.j_max_rad_s3);
        // Jerk time tj and acceleration-phase duration ta (includes both jerk segments), cruise tv.
        let (mut tj, mut ta) =
            if v * j >= a * a { (a / j, a / j + v / a) } else { ((v / j).sqrt(), 2.0 * (v / j).sqrt()) };
        let mut tv = dist / v - ta;
        if tv < 0.0 {
            tv = 0.0;
            if dist >= 2.0 * a * a * a / (j * j) {
                tj = a / j;
                ta = 0.5 * tj + (0.25 * tj * tj + dist / a).sqrt();
            } else {
                tj = (0.5 * dist / j).cbrt();
                ta = 2.0 * tj;
            }
        }
        let tc = (ta - 2.0 * tj).max(0.0);
        let sign = if end >= start { 1.0 } else { -1.0 };
        let durs = [tj, tc, tj, tv, tj, tc, tj];
        let jerk = [j, 0.0, -j, 0.0, -j, 0.0, j].map(|x| x * sign);
        Ok(Self::from_segments(start, end, durs, jerk))
    }

    fn from_segments(start: f64, end: f64, durs: [f64; 7], jerk: [f64; 7]) -> Self {
        let mut seg_t = [0.0; 8];
        let mut seg_state = [[0.0; 3]; 8];
        for k in 0..7 {
            let [p, v, a] = seg_state[k];
            let (t, jk) = (durs[k], jerk[k]);
            seg_state[k + 1] =
                [p + v * t + a * t * t / 2.0 + jk * t * t * t / 6.0, v + a * t + jk * t * t / 2.0, a + jk * t];
            seg_t[k + 1] = seg_t[k] + t;
        }
        Self { start, end, seg_t, seg_state, jerk }
    }

    /// The same path stretched in time to `duration_s` (≥ the present duration): speeds scale
    /// by 1/k, accelerations by 1/k², jerks by 1/k³, so every limit still holds.
    pub fn stretched(&self, duration_s: f64) -> Self {
        let d = self.duration_s();
        if !(duration_s > d && d > 0.0) {
            return *self;
        }
        let k = duration_s / d;
        let mut durs = [0.0; 7];
        for (i, x) in durs.iter_mut().enumerate() {
            *x = (self.seg_t[i + 1] - self.seg_t[i]) * k;
        }
        Self::from_segments(self.start, self.end, durs, self.jerk.map(|j| j / (k * k * k)))
    }

    /// Duration (s).
    pub fn duration_s(&self) -> f64 {
        self.seg_t[7]
    }

    /// Position (rad), speed (rad/s) and acceleration (rad/s²) at `t_s` (held outside the profile).
    pub fn eval(&self, t_s: f64) -> [f64; 3] {
        if t_s >= self.seg_t[7] {
            return [self.end, 0.0, 0.0];
        }
        if t_s <= 0.0 {
            return [self.start, 0.0, 0.0];
        }
        let k = (0..7).rev().find(|&k| t_s >= self.seg_t[k]).unwrap_or(0);
        let t = t_s - self.seg_t[k];
        let [p, v, a] = self.seg_state[k];
        let j = self.jerk[k];
        [self.start + p + v * t + a * t * t / 2.0 + j * t * t * t / 6.0, v + a * t + j * t * t / 2.0, a + j * t]
    }
}

impl fmt::Display for SCurve {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "S-curve {} → {} rad in {:.4} s", self.start, self.end, self.duration_s())
    }
}

/// The naive move: a minimum-time S-curve per axis from `from_rad = [α_x, α_y]` to `to_rad`
/// within `limits`, the shorter stretched in time to the longer's duration so that both
/// axes start and stop together; sampled every `sample_dt_s` into a [`Trajectory`]. Returns
/// the trajectory and the two profiles (for reference calculations).
pub fn naive_move(
    from_rad: [f64; 2],
    to_rad: [f64; 2],
    limits: &NaiveMoveLimits,
    sample_dt_s: f64,
) -> Result<(Trajectory, [SCurve; 2]), TrajectoryError> {
    if !(sample_dt_s.is_finite() && (1e-5..=0.1).contains(&sample_dt_s)) {
        return Err(TrajectoryError::BadMove { what: "sample_dt_s", value: sample_dt_s, allowed: "1e-5 to 0.1 s" });
    }
    let cx = SCurve::new(from_rad[0], to_rad[0], limits)?;
    let cy = SCurve::new(from_rad[1], to_rad[1], limits)?;
    let dur = cx.duration_s().max(cy.duration_s());
    let curves = [cx.stretched(dur), cy.stretched(dur)];
    // Knots every sample_dt_s and one at the end: i·dt < dur for i < n ≤ dur/dt + 1.
    let n = (dur / sample_dt_s).ceil().max(1.0) as usize;
    let mut t = Vec::with_capacity(n + 1);
    let (mut ax, mut ay) = (Vec::with_capacity(n + 1), Vec::with_capacity(n + 1));
    for i in 0..=n {
        let ti = if i == n { dur.max(sample_dt_s) } else { i as f64 * sample_dt_s };
        t.push(ti);
        ax.push(curves[0].eval(ti)[0]);
        ay.push(curves[1].eval(ti)[0]);
    }
    Ok((Trajectory::from_knots(t, ax, ay)?, curves))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_ignores_other_columns() {
        let text = "t, alpha_dot_x ,alpha_x,alpha_y,note\n0.5,9,1.0,2.0,x\n\n1.5, 9, 3.0, 2.5 ,y\n";
        let tr = Trajectory::from_csv(text).unwrap();
        assert_eq!(tr.len(), 2);
        assert_eq!(tr.duration_s(), 1.0);
        assert_eq!(tr.sample(0.5), [2.0, 2.25]);
        assert_eq!(tr.sample(-1.0), [1.0, 2.0]);
        assert_eq!(tr.sample(9.0), [3.0, 2.5]);
        assert!(matches!(
            tr.check_range(1, 0.0, 2.4),
            Err(TrajectoryError::OutOfRange { line: 4, column: "alpha_y", .. })
        ));
    }

    #[test]
    fn bad_files_name_line_and_column() {
        let cases: [(&str, &str); 9] = [
            ("", "empty"),
            ("t,alpha_x,alpha_y\n", "no knots"),
            ("t,alpha_x\n0,1\n", "line 1: missing column \"alpha_y\""),
            ("time,alpha_x,alpha_y\n0,1,2\n", "line 1: missing column \"t\""),
            ("t,alpha_x,alpha_y\n0,1,2\n1,x1,2\n", "line 3, column \"alpha_x\" (field 2): \"x1\""),
            ("t,alpha_x,alpha_y\n0,1,2\n1,1,NaN\n", "line 3, column \"alpha_y\" (field 3): NaN is not finite"),
            (
                "t,alpha_x,alpha_y\n0,1,2\n\n0,1,2\n",
                "line 4, column \"t\": time 0 s does not increase (previous knot, line 2",
            ),
            ("t,alpha_x,alpha_y\n0,1,2\n1,1\n", "line 3: 2 fields, the header has 3"),
            ("t,alpha_x,alpha_y,t\n0,1,2,3\n", "column \"t\" appears twice, at fields 1 and 4"),
        ];
        for (text, want) in cases {
            let e = Trajectory::from_csv(text).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
        assert!(Trajectory::from_csv("t,alpha_x,alpha_y\n0,inf,2\n")
            .unwrap_err()
            .to_string()
            .contains("inf is not finite"));
        assert!(Trajectory::from_knots(vec![0.0, 0.0], vec![1.0; 2], vec![1.0; 2]).is_err());
        assert!(Trajectory::from_knots(vec![0.0], vec![f64::NAN], vec![1.0]).is_err());
    }

    /// CSV text of knots every `dt` over `[0, end]` of `f(t) = [α, α̇, α̈]` (the same on both
    /// axes, y offset by 1 rad) with the columns `cols` (3, 5 or 7 of the plan's layout).
    fn csv_of(f: impl Fn(f64) -> [f64; 3], end: f64, dt: f64, cols: usize) -> String {
        let names = ["t", "alpha_x", "alpha_y", "dalpha_x", "dalpha_y", "ddalpha_x", "ddalpha_y"];
        let mut text = names[..cols].join(",") + ",x\n";
        let n = (end / dt).ceil() as usize;
        for i in 0..=n {
            let t = (i as f64 * dt).min(end);
            let [p, v, a] = f(t);
            let row = [t, p, p + 1.0, v, v, a, a];
            let fields: Vec<String> = row[..cols].iter().map(|x| format!("{x:e}")).collect();
            text += &(fields.join(",") + ",0\n");
        }
        text
    }

    /// Hermite interpolation from the derivative columns: exact for polynomials of its degree
    /// (cubic with speeds, quintic with speeds and accelerations), linear without them
    /// (unchanged), and on a coarsely sampled jerk-limited move (piecewise cubic, knots off its
    /// segments) far closer to the move than linear interpolation, quintic closest.
    #[test]
    fn derivative_columns_give_hermite_interpolation() {
        let cubic = |t: f64| [1.0 + t * (2.0 + t * (-3.0 + t)), 2.0 + t * (-6.0 + 3.0 * t), -6.0 + 6.0 * t];
        let quintic = |t: f64| {
            let c = [0.5, -1.0, 2.0, 0.7, -0.4, 0.3];
            let p = c.iter().rev().fold(0.0, |acc, &ci| acc * t + ci);
            let v = (1..6).rev().fold(0.0, |acc, i| acc * t + i as f64 * c[i]);
            let a = (2..6).rev().fold(0.0, |acc, i| acc * t + (i * (i - 1)) as f64 * c[i]);
            [p, v, a]
        };
        let max_err = |tr: &Trajectory, f: &dyn Fn(f64) -> [f64; 3], end: f64| {
            (0..=4000).map(|i| end * i as f64 / 4000.0).fold(0.0f64, |m, t| {
                let s = tr.sample(t);
                m.max((s[0] - f(t)[0]).abs()).max((s[1] - 1.0 - f(t)[0]).abs())
            })
        };
        let tr = Trajectory::from_csv(&csv_of(cubic, 2.0, 0.3, 5)).unwrap();
        assert_eq!(tr.interpolation(), Interpolation::CubicHermite);
        assert!(max_err(&tr, &cubic, 2.0) < 1e-12, "{}", max_err(&tr, &cubic, 2.0));
        let tr = Trajectory::from_csv(&csv_of(quintic, 2.0, 0.3, 7)).unwrap();
        assert_eq!(tr.interpolation(), Interpolation::QuinticHermite);
        assert!(max_err(&tr, &quintic, 2.0) < 1e-12, "{}", max_err(&tr, &quintic, 2.0));
        let tr = Trajectory::from_csv(&csv_of(quintic, 2.0, 0.3, 3)).unwrap();
        assert_eq!(tr.interpolation(), Interpolation::Linear);
        // Linear as before: the chord between knots.
        let (k0, k1) = (quintic(0.3)[0], quintic(0.6)[0]);
        assert!((tr.sample(0.4)[0] - (k0 + (0.1 / 0.3) * (k1 - k0))).abs() < 1e-15);
        // A jerk-limited move of 30 rad sampled every 50 ms (its jerk changes between knots).
        let lim = NaiveMoveLimits { v_max_rad_s: 19.0, a_max_rad_s2: 47.0, j_max_rad_s3: 530.0 };
        let c = SCurve::new(10.0, 40.0, &lim).unwrap();
        let d = c.duration_s();
        let f = |t: f64| c.eval(t);
        let errs = [3, 5, 7].map(|cols| max_err(&Trajectory::from_csv(&csv_of(f, d, 0.05, cols)).unwrap(), &f, d));
        eprintln!(
            "S-curve over {d:.3} s, knots every 50 ms: max |error| linear {:.2e}, cubic {:.2e}, quintic {:.2e} rad",
            errs[0], errs[1], errs[2]
        );
        assert!(errs[2] < errs[1] && errs[1] < 0.1 * errs[0], "{errs:?}");
        assert!(errs[2] < 1e-3, "{errs:?}");
    }

    /// The derivative columns are checked as the required ones: pairs complete, no duplicates,
    /// numbers, finite; a byte-order mark is accepted; an interpolant that overshoots the
    /// range between knots in range is refused naming both lines.
    #[test]
    fn derivative_columns_are_checked() {
        let cases: [(&str, &str); 7] = [
            ("t,alpha_x,alpha_y,dalpha_x\n0,1,2,3\n", "line 1: column \"dalpha_x\" without column \"dalpha_y\""),
            ("t,alpha_x,alpha_y,dalpha_y\n0,1,2,3\n", "column \"dalpha_y\" without column \"dalpha_x\""),
            ("t,alpha_x,alpha_y,ddalpha_x,ddalpha_y\n0,1,2,3,4\n", "column \"ddalpha_x\" without column \"dalpha_x\""),
            (
                "t,alpha_x,alpha_y,dalpha_x,dalpha_y,dalpha_x\n0,1,2,3,4,5\n",
                "\"dalpha_x\" appears twice, at fields 4 and 6",
            ),
            (
                "t,alpha_x,alpha_y,dalpha_x,dalpha_y\n0,1,2,3,4\n1,1,2,3,v\n",
                "line 3, column \"dalpha_y\" (field 5): \"v\"",
            ),
            (
                "t,dalpha_x,dalpha_y,ddalpha_x,ddalpha_y,alpha_x,alpha_y\n0,0,0,0,NaN,1,2\n",
                "line 2, column \"ddalpha_y\" (field 5): NaN is not finite",
            ),
            ("\u{feff}time,alpha_x,alpha_y\n0,1,2\n", "line 1: missing column \"t\""),
        ];
        for (text, want) in cases {
            let e = Trajectory::from_csv(text).unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
        let tr = Trajectory::from_csv("\u{feff}t,alpha_x,alpha_y\n0,1,2\n1,3,4\n").unwrap();
        assert_eq!(tr.sample(0.5), [2.0, 3.0]);
        // Knots at 1 and 2 rad, leaving at 10 rad/s: the cubic reaches 2.79 rad in between.
        let tr = Trajectory::from_csv("t,alpha_x,alpha_y,dalpha_x,dalpha_y\n0,1,5,10,0\n\n1,2,5,0,0\n").unwrap();
        assert!(tr.check_range(1, 0.0, 6.0).is_ok());
        let e = tr.check_range(0, 0.0, 2.4).unwrap_err();
        assert!(matches!(e, TrajectoryError::InterpolatedOutOfRange { line: 2, next_line: 4, column: "alpha_x", .. }));
        assert!(e.to_string().starts_with("between lines 2 and 4, column \"alpha_x\""), "{e}");
        assert!(tr.check_range(0, 0.0, 3.0).is_ok());
    }

    /// The S-curve against a direct numerical integration of its jerk, and its limits.
    #[test]
    fn s_curve_reaches_target_within_limits() {
        let lim = NaiveMoveLimits { v_max_rad_s: 12.0, a_max_rad_s2: 30.0, j_max_rad_s3: 300.0 };
        for &(a, b) in &[(10.0, 40.0), (40.0, 10.0), (5.0, 5.5), (5.0, 5.0001), (20.0, 27.0)] {
            let c = SCurve::new(a, b, &lim).unwrap();
            let d = c.duration_s();
            let end = c.eval(d - 1e-12);
            assert!((end[0] - b).abs() < 1e-9 && end[1].abs() < 1e-8 && end[2].abs() < 1e-6, "{c}: {end:?}");
            let n = 20_000;
            let (mut vmax, mut amax) = (0.0f64, 0.0f64);
            let mut p_int = a;
            let mut prev = c.eval(0.0);
            for i in 1..=n {
                let t = d * i as f64 / n as f64;
                let s = c.eval(t);
                vmax = vmax.max(s[1].abs());
                amax = amax.max(s[2].abs());
                let jk = (s[2] - prev[2]) / (d / n as f64);
                assert!(jk.abs() <= 300.0 * (1.0 + 1e-6), "jerk {jk}");
                p_int += 0.5 * (s[1] + prev[1]) * d / n as f64;
                prev = s;
            }
            assert!(vmax <= 12.0 * (1.0 + 1e-9) && amax <= 30.0 * (1.0 + 1e-9), "{vmax} {amax}");
            assert!((p_int - b).abs() < 1e-5 * (1.0 + (b - a).abs()), "{p_int} vs {b}");
        }
        // Long move: 30 rad at v = 12: 30/12 + a/j... duration = dist/v + v/a + a/j.
        let c = SCurve::new(0.0, 30.0, &lim).unwrap();
        assert!((c.duration_s() - (30.0 / 12.0 + 12.0 / 30.0 + 30.0 / 300.0)).abs() < 1e-12);
    }

    #[test]
    fn naive_move_synchronizes_axes() {
        let lim = NaiveMoveLimits::default();
        let (tr, c) = naive_move([10.0, 20.0], [12.0, 50.0], &lim, 1e-3).unwrap();
        assert!((c[0].duration_s() - c[1].duration_s()).abs() < 1e-12);
        assert!((tr.duration_s() - c[1].duration_s()).abs() < 1e-3 + 1e-12);
        assert_eq!(tr.sample(1e9), [12.0, 50.0]);
        let mid = c[0].eval(0.5 * c[0].duration_s());
        assert!((mid[0] - 11.0).abs() < 1e-9 && mid[1].abs() <= lim.v_max_rad_s);
        assert!(naive_move([0.0; 2], [1.0; 2], &lim, 0.0).is_err());
        let bad = NaiveMoveLimits { a_max_rad_s2: -1.0, ..lim };
        assert!(naive_move([0.0; 2], [1.0; 2], &bad, 1e-3).is_err());
    }
}
