//! `cbrc tune`: searches planner parameters in closed loop on the simulated crane
//! ([`crate::closed_loop`]) over a move set ([`crate::moves`]), on all cores.
//!
//! # Candidates and scores
//! A candidate is the input configuration's `[planner]` parameters with the tuned ones
//! replaced (values rounded to 4 significant digits, integers to whole numbers, so the written
//! configuration is readable). Each is run on the move set at the nominal plant and, with
//! `--robust PCT`, also on plants whose pendulum lengths are `1 ∓ PCT/100` times the
//! configuration's. The aggregate over those runs: mean move duration `T` (s), worst residual
//! swing `R` (m), highest tension, worst tension margin `M` (N), failed moves, slack events.
//!
//! A candidate is **feasible** when no move failed, no cable went slack, `R ≤ --max-residual-mm`
//! and `M ≥ --min-margin-n`. Objectives (lower is better):
//! - `time` (default): `T` (s);
//! - `swing`: `R` in mm;
//! - `weighted:time=a,swing=b,margin=c`: `a·T[s] + b·R[mm] − c·M[N]` (missing weights 0;
//!   `weighted` alone is `time=1,swing=1`).
//!
//! An infeasible candidate scores `1000 + 100·failures + 10·slack events + the objective +
//! its violations (mm over the residual limit, N under the margin limit)`, so infeasible
//! candidates rank after every feasible one and among themselves by how far off they are.
//! Candidates with the same score rank by the worst residual swing, then by the worst tension
//! margin (higher first), then by their order: a tie on the objective can still write changed
//! parameters, for a smaller swing or a wider margin, and the summary says so.
//!
//! # Searches
//! - `grid`: every combination of `N` evenly spaced values per parameter (`NAME=LO:HI:N`,
//!   N default 4); refused when it exceeds `--budget`.
//! - `random`: `--budget` candidates drawn uniformly in the ranges (SplitMix64 seeded by `--seed`).
//! - `nelder-mead`: the simplex method in the box normalized to `[0, 1]` per parameter
//!   (points clamped into it), starting from the input configuration, initial steps of a
//!   quarter of each range; each iteration evaluates its reflection, expansion and both
//!   contractions at once (in parallel), then takes the step the method would take.
//!   Stops after `--budget` evaluations.
//!
//! The input configuration's own parameters (`default`) are always evaluated first. Every
//! evaluation is deterministic for `--seed` (the plant's noise), and candidates are generated
//! and ranked without regard to which thread finished first: the same seed gives the same result.
//!
//! # Outputs
//! `--out` is the input configuration with the changed `[planner]` keys edited, so it may be the
//! `--config` file itself (updated in place). Checked before the search: neither output is the
//! `--moves` file, `--plot` is not the `--config` file, and the two are not the same file
//! ([`crate::outputs::check_outputs`]'s parts). A file that cannot be written is reported after
//! the results are printed, and no partial file the command created is left.

use crate::closed_loop::{run_set, LoopOptions, MoveScore, SetScore};
use crate::moves::{load_moves, Move};
use anyhow::{anyhow, bail, Context, Result};
use cbrc_model::config::CraneConfig;
use cbrc_model::num::Num;
use cbrc_planner::{PlanMode, PlannerParams};
use serde::Serialize;
use serde_json::json;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

/// The parameters tuned without `--param`: `NAME, LO, HI, N`. The swing bound and the tension
/// margin trade speed against swing during the move and against the cables' distance from
/// their limits on the real plant (whose stepper ripple the planner's model does not have);
/// the residual tolerance trades the planner's acceptance of a plan against residual swing.
pub const DEFAULT_PARAMS: [(&str, f64, f64, usize); 3] =
    [("swing_max_rad", 0.03, 0.3, 4), ("tension_margin_n", 0.0, 1.5, 4), ("residual_tol_m", 5e-5, 2e-3, 3)];

/// Search methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Search {
    /// Every combination of N values per parameter.
    Grid,
    /// Uniform random candidates.
    Random,
    /// Nelder–Mead simplex in the normalized box.
    NelderMead,
}

/// `cbrc tune`.
#[derive(Debug, clap::Args)]
pub struct TuneArgs {
    /// Crane configuration (TOML); default: the embedded prototype. Its [planner] table is the starting point.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Moves file (docs/moves.md); default: the default set of config/moves-default.toml, scaled to the working range.
    #[arg(long, value_name = "FILE")]
    pub moves: Option<PathBuf>,
    /// A parameter to tune, NAME=LO:HI[:N] (N values for the grid, default 4); repeatable.
    /// Default: swing_max_rad=0.03:0.3:4, tension_margin_n=0:1.5:4, residual_tol_m=5e-5:2e-3:3.
    #[arg(long = "param", value_name = "NAME=LO:HI[:N]")]
    pub params: Vec<String>,
    /// Search method.
    #[arg(long, value_enum, default_value = "grid")]
    pub search: Search,
    /// Candidates to evaluate besides the default: for grid a cap (default none), for random and
    /// nelder-mead the count (default 24; nelder-mead needs at least one more than the parameters).
    #[arg(long)]
    pub budget: Option<usize>,
    /// Objective: time, swing, or weighted:time=A,swing=B,margin=C.
    #[arg(long, default_value = "time")]
    pub objective: String,
    /// Also evaluate each candidate with the plant's pendulum lengths off by ±PCT percent (0, 50].
    #[arg(long, value_name = "PCT")]
    pub robust: Option<f64>,
    /// Plan mode of the moves: swing-free or robust.
    #[arg(long, default_value = "swing-free")]
    pub mode: String,
    /// Feasibility: largest residual swing (mm). Range (0, 1000].
    #[arg(long, default_value_t = 2.0)]
    pub max_residual_mm: f64,
    /// Feasibility: smallest tension margin to [T_min, T_max] on the plant (N). Range [-100, 100].
    /// Default -limits.tension_min_n: every cable stays taut (the plant's stepper ripple takes
    /// the tension below the planner's T_min, which its model does not have).
    #[arg(long)]
    pub min_margin_n: Option<f64>,
    /// Worker threads; default: the available parallelism.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Seed of the plant's noise and of the random search.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write the trade-off plot (duration against residual swing, Pareto front marked) as SVG.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Write the configuration with the best parameters (only the changed keys of the input edited);
    /// may be the --config file (updated in place), not the --moves file or the --plot.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// One tuned parameter's range.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamRange {
    /// Its name (a `PlannerParams` field).
    pub name: &'static str,
    /// Lowest value.
    pub lo: f64,
    /// Highest value.
    pub hi: f64,
    /// Grid points.
    pub n: usize,
}

impl ParamRange {
    /// Parses `NAME=LO:HI[:N]`, checked against the parameter's allowed range.
    pub fn parse(s: &str) -> Result<Self> {
        let names = PlannerParams::NAMES.join(", ");
        let (name, range) =
            s.split_once('=').ok_or_else(|| anyhow!("--param {s:?}: expected NAME=LO:HI[:N], NAME one of {names}"))?;
        let name = name.trim().strip_prefix("planner.").unwrap_or(name.trim());
        let name = *PlannerParams::NAMES
            .iter()
            .find(|n| **n == name)
            .ok_or_else(|| anyhow!("--param {s:?}: unknown parameter {name:?}: allowed {names}"))?;
        let parts: Vec<&str> = range.split(':').collect();
        if !(2..=3).contains(&parts.len()) {
            bail!("--param {s:?}: expected {name}=LO:HI or {name}=LO:HI:N");
        }
        let num = |t: &str, what: &str| -> Result<f64> {
            t.trim().parse::<f64>().map_err(|_| anyhow!("--param {s:?}: {what} {t:?} is not a number"))
        };
        let (lo, hi) = (num(parts[0], "LO")?, num(parts[1], "HI")?);
        let n = match parts.get(2) {
            Some(t) => {
                t.trim().parse::<usize>().map_err(|_| anyhow!("--param {s:?}: N {t:?} is not a whole number"))?
            }
            None => 4,
        };
        let (a_lo, incl, a_hi) = PlannerParams::range(name).unwrap_or((f64::NAN, true, f64::NAN));
        let inside = |v: f64| v.is_finite() && (if incl { v >= a_lo } else { v > a_lo }) && v <= a_hi;
        let allowed = PlannerParams::allowed(name).unwrap_or_default();
        if !(inside(lo) && inside(hi)) {
            bail!("--param {s:?}: {name} must lie in {allowed} (got {}:{})", Num(lo), Num(hi));
        }
        if lo >= hi {
            bail!("--param {s:?}: LO must be below HI (got {}:{})", Num(lo), Num(hi));
        }
        if PlannerParams::is_integer(name) && (lo.fract() != 0.0 || hi.fract() != 0.0) {
            bail!("--param {s:?}: {name} is a whole number: LO and HI must be whole");
        }
        if !(2..=50).contains(&n) {
            bail!("--param {s:?}: N = {n} grid values: allowed 2 to 50");
        }
        Ok(Self { name, lo, hi, n })
    }

    /// The value at `u ∈ [0, 1]`, rounded (4 significant digits; integers whole).
    pub fn at(&self, u: f64) -> f64 {
        let v = self.lo + u.clamp(0.0, 1.0) * (self.hi - self.lo);
        round_param(self.name, v).clamp(self.lo, self.hi)
    }

    /// Where `v` lies in the range, in `[0, 1]`.
    pub fn unit_of(&self, v: f64) -> f64 {
        ((v - self.lo) / (self.hi - self.lo)).clamp(0.0, 1.0)
    }
}

/// A parameter value as written: whole for integers, else 4 significant digits.
pub fn round_param(name: &str, v: f64) -> f64 {
    if PlannerParams::is_integer(name) {
        return v.round();
    }
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let e = v.abs().log10().floor() as i32 - 3;
    let s = 10f64.powi(e);
    let r = (v / s).round() * s;
    // Clean up the binary residue of the scaling (e.g. 0.30000000000000004).
    format!("{r:.*e}", 3).parse().unwrap_or(r)
}

/// The objective.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Objective {
    /// Mean duration.
    Time,
    /// Worst residual swing.
    Swing,
    /// `a·T + b·R[mm] − c·M`.
    Weighted {
        /// Weight of the mean duration (1/s).
        time: f64,
        /// Weight of the residual swing (1/mm).
        swing: f64,
        /// Weight of the tension margin (1/N).
        margin: f64,
    },
}

impl Objective {
    /// Parses `time`, `swing`, `weighted[:time=A,swing=B,margin=C]`.
    pub fn parse(s: &str) -> Result<Self> {
        let allowed = "allowed time, swing, weighted:time=A,swing=B,margin=C (weights >= 0)";
        match s {
            "time" => return Ok(Objective::Time),
            "swing" => return Ok(Objective::Swing),
            "weighted" => return Ok(Objective::Weighted { time: 1.0, swing: 1.0, margin: 0.0 }),
            _ => {}
        }
        let rest = s.strip_prefix("weighted:").ok_or_else(|| anyhow!("--objective {s:?}: {allowed}"))?;
        if rest.split(',').all(|p| p.trim().is_empty()) {
            bail!(
                "--objective {s:?}: the weight list after \"weighted:\" is empty: give weighted:time=A,swing=B,margin=C \
                 (weights >= 0, at least one above 0, missing ones 0), or weighted alone for time=1,swing=1"
            );
        }
        let (mut time, mut swing, mut margin) = (0.0, 0.0, 0.0);
        for part in rest.split(',').filter(|p| !p.trim().is_empty()) {
            let (k, v) = part.split_once('=').ok_or_else(|| anyhow!("--objective {s:?}: {part:?}: {allowed}"))?;
            let w: f64 = v.trim().parse().map_err(|_| anyhow!("--objective {s:?}: weight {v:?} is not a number"))?;
            if !(w.is_finite() && w >= 0.0) {
                bail!("--objective {s:?}: weight {} of {k}: {allowed}", Num(w));
            }
            match k.trim() {
                "time" => time = w,
                "swing" => swing = w,
                "margin" => margin = w,
                other => bail!("--objective {s:?}: unknown term {other:?}: {allowed}"),
            }
        }
        if time == 0.0 && swing == 0.0 && margin == 0.0 {
            bail!("--objective {s:?}: every weight is 0: {allowed}");
        }
        Ok(Objective::Weighted { time, swing, margin })
    }

    fn value(&self, a: &Aggregate) -> f64 {
        let r_mm = a.residual_swing_m_max * 1e3;
        match *self {
            Objective::Time => a.duration_s_mean,
            Objective::Swing => r_mm,
            Objective::Weighted { time, swing, margin } => {
                time * a.duration_s_mean + swing * r_mm - margin * a.min_tension_margin_n
            }
        }
    }
}

/// A candidate's results over its runs (nominal, and the off-nominal plants with `--robust`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Aggregate {
    /// Mean move duration (s).
    pub duration_s_mean: f64,
    /// Worst residual swing (m).
    pub residual_swing_m_max: f64,
    /// Highest cable tension (N).
    pub peak_tension_n: f64,
    /// Worst tension margin (N).
    pub min_tension_margin_n: f64,
    /// Failed moves.
    pub failures: usize,
    /// Slack events.
    pub slack_events: u64,
    /// Simulated seconds.
    pub simulated_s: f64,
    /// The moves of the nominal run.
    pub moves: Vec<MoveScore>,
}

impl Aggregate {
    fn of(runs: &[SetScore]) -> Self {
        let ok: Vec<f64> = runs.iter().map(|r| r.duration_s_mean).filter(|d| d.is_finite()).collect();
        Self {
            duration_s_mean: if ok.is_empty() { f64::NAN } else { ok.iter().sum::<f64>() / ok.len() as f64 },
            residual_swing_m_max: runs.iter().map(|r| r.residual_swing_m_max).fold(0.0, f64::max),
            peak_tension_n: runs.iter().map(|r| r.peak_tension_n).fold(0.0, f64::max),
            min_tension_margin_n: runs.iter().map(|r| r.min_tension_margin_n).fold(f64::INFINITY, f64::min),
            failures: runs.iter().map(|r| r.failures).sum(),
            slack_events: runs.iter().map(|r| r.slack_events).sum(),
            simulated_s: runs.iter().map(|r| r.simulated_s).sum(),
            moves: runs.first().map(|r| r.moves.clone()).unwrap_or_default(),
        }
    }
}

/// An evaluated candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluated {
    /// Order of generation (0: the default).
    pub index: usize,
    /// The full parameter set.
    pub params: PlannerParams,
    /// Its results.
    pub agg: Aggregate,
    /// Feasible (see the module documentation).
    pub feasible: bool,
    /// Score, lower is better.
    pub score: f64,
    /// The objective's value without the infeasibility penalty.
    pub objective: f64,
}

/// Everything fixed during a tuning run.
pub struct Tuner<'a> {
    /// The crane.
    pub cfg: &'a CraneConfig,
    /// The move set.
    pub moves: &'a [Move],
    /// Plan mode and seed.
    pub mode: PlanMode,
    /// Seed.
    pub seed: u64,
    /// Pendulum-length scales of the runs (1 first).
    pub length_scales: Vec<f64>,
    /// Objective.
    pub objective: Objective,
    /// Feasibility: residual swing (m).
    pub max_residual_m: f64,
    /// Feasibility: tension margin (N).
    pub min_margin_n: f64,
    /// Worker threads.
    pub jobs: usize,
}

impl Tuner<'_> {
    /// Evaluates one candidate on every plant.
    pub fn evaluate(&self, params: &PlannerParams) -> Result<Aggregate> {
        let runs = self
            .length_scales
            .iter()
            .map(|&s| {
                run_set(
                    self.cfg,
                    params,
                    self.moves,
                    &LoopOptions { mode: self.mode, seed: self.seed, length_scale: s },
                )
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Aggregate::of(&runs))
    }

    /// Feasibility, score and the objective's value of an aggregate.
    pub fn score(&self, a: &Aggregate) -> (bool, f64, f64) {
        let over_mm = ((a.residual_swing_m_max - self.max_residual_m) * 1e3).max(0.0);
        let under_n = (self.min_margin_n - a.min_tension_margin_n).max(0.0);
        let feasible = a.failures == 0 && a.slack_events == 0 && over_mm == 0.0 && under_n == 0.0;
        let value = self.objective.value(a);
        if feasible {
            (true, value, value)
        } else {
            let base = if value.is_finite() { value } else { 100.0 };
            (false, 1000.0 + 100.0 * a.failures as f64 + 10.0 * a.slack_events as f64 + base + over_mm + under_n, value)
        }
    }

    /// Evaluates a batch on `jobs` threads; results in the batch's order.
    pub fn evaluate_batch(
        &self,
        batch: &[PlannerParams],
        first_index: usize,
        progress: &indicatif::ProgressBar,
    ) -> Result<Vec<Evaluated>> {
        let next = AtomicUsize::new(0);
        let out: Mutex<Vec<Option<Result<Aggregate>>>> = Mutex::new((0..batch.len()).map(|_| None).collect());
        std::thread::scope(|s| {
            for _ in 0..self.jobs.min(batch.len()).max(1) {
                s.spawn(|| loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= batch.len() {
                        break;
                    }
                    let r = self.evaluate(&batch[i]);
                    out.lock().unwrap_or_else(|e| e.into_inner())[i] = Some(r);
                    progress.inc(1);
                });
            }
        });
        let results = out.into_inner().unwrap_or_else(|e| e.into_inner());
        results
            .into_iter()
            .zip(batch)
            .enumerate()
            .map(|(i, (r, p))| {
                let agg = r.ok_or_else(|| anyhow!("candidate {} was not evaluated", first_index + i))??;
                let (feasible, score, objective) = self.score(&agg);
                Ok(Evaluated { index: first_index + i, params: p.clone(), agg, feasible, score, objective })
            })
            .collect()
    }
}

/// SplitMix64: a small, well-mixed deterministic generator.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The base parameters with the tuned ones set from unit coordinates.
fn candidate(base: &PlannerParams, ranges: &[ParamRange], u: &[f64]) -> Result<PlannerParams> {
    let mut p = base.clone();
    for (r, &ui) in ranges.iter().zip(u) {
        p.set(r.name, r.at(ui)).map_err(|e| anyhow!("{e}"))?;
    }
    p.validate().map_err(|e| anyhow!("{e}"))?;
    Ok(p)
}

/// The result of a search.
pub struct Outcome {
    /// Every evaluated candidate, the default first.
    pub all: Vec<Evaluated>,
    /// Wall time (s).
    pub elapsed_s: f64,
}

impl Outcome {
    /// Candidates best first; equal scores (durations are whole control periods, so ties
    /// happen) by smaller residual swing, then larger tension margin, then generation order.
    pub fn ranked(&self) -> Vec<&Evaluated> {
        let mut v: Vec<&Evaluated> = self.all.iter().collect();
        v.sort_by(|a, b| {
            a.score
                .total_cmp(&b.score)
                .then(a.agg.residual_swing_m_max.total_cmp(&b.agg.residual_swing_m_max))
                .then(b.agg.min_tension_margin_n.total_cmp(&a.agg.min_tension_margin_n))
                .then(a.index.cmp(&b.index))
        });
        v
    }

    /// The non-dominated candidates in (mean duration, worst residual swing) among those
    /// without failed moves, by duration.
    pub fn pareto(&self) -> Vec<&Evaluated> {
        let ok: Vec<&Evaluated> =
            self.all.iter().filter(|e| e.agg.failures == 0 && e.agg.duration_s_mean.is_finite()).collect();
        let dominated = |a: &Evaluated| {
            ok.iter().any(|b| {
                let (bt, br, at, ar) = (
                    b.agg.duration_s_mean,
                    b.agg.residual_swing_m_max,
                    a.agg.duration_s_mean,
                    a.agg.residual_swing_m_max,
                );
                bt <= at && br <= ar && (bt < at || br < ar)
            })
        };
        let mut front: Vec<&Evaluated> = ok.iter().copied().filter(|a| !dominated(a)).collect();
        front.sort_by(|a, b| a.agg.duration_s_mean.total_cmp(&b.agg.duration_s_mean).then(a.index.cmp(&b.index)));
        front.dedup_by(|a, b| a.params == b.params);
        front
    }
}

/// Runs the search.
pub fn search(
    tuner: &Tuner,
    base: &PlannerParams,
    ranges: &[ParamRange],
    method: Search,
    budget: Option<usize>,
    progress: &indicatif::ProgressBar,
) -> Result<Outcome> {
    let t0 = Instant::now();
    let budget_n = budget.unwrap_or(24);
    if budget_n == 0 || budget_n > 100_000 {
        bail!("--budget {budget_n}: allowed 1 to 100000");
    }
    let all: Vec<Evaluated> = match method {
        Search::Grid => {
            let count: usize = ranges.iter().map(|r| r.n).product();
            if let Some(b) = budget {
                if count > b {
                    bail!(
                        "the grid has {count} points, more than --budget {b}: lower the N of --param NAME=LO:HI:N or raise --budget"
                    );
                }
            }
            progress.set_length(count as u64 + 1);
            let mut batch = vec![base.clone()];
            for k in 0..count {
                let mut rem = k;
                let u: Vec<f64> = ranges
                    .iter()
                    .map(|r| {
                        let i = rem % r.n;
                        rem /= r.n;
                        i as f64 / (r.n - 1) as f64
                    })
                    .collect();
                batch.push(candidate(base, ranges, &u)?);
            }
            tuner.evaluate_batch(&batch, 0, progress)?
        }
        Search::Random => {
            progress.set_length(budget_n as u64 + 1);
            let mut rng = SplitMix64(tuner.seed ^ 0x7475_6e65);
            let mut batch = vec![base.clone()];
            for _ in 0..budget_n {
                let u: Vec<f64> = ranges.iter().map(|_| rng.unit()).collect();
                batch.push(candidate(base, ranges, &u)?);
            }
            tuner.evaluate_batch(&batch, 0, progress)?
        }
        Search::NelderMead => {
            if budget_n < ranges.len() + 1 {
                bail!(
                    "--budget {budget_n}: nelder-mead needs at least {} evaluations for {} (its first simplex)",
                    ranges.len() + 1,
                    cbrc_model::num::count(ranges.len(), "parameter")
                );
            }
            progress.set_length(budget_n as u64 + 1);
            nelder_mead(tuner, base, ranges, budget_n, progress)?
        }
    };
    Ok(Outcome { all, elapsed_s: t0.elapsed().as_secs_f64() })
}

/// Nelder–Mead in the unit box with speculative parallel trial points (see the module docs).
fn nelder_mead(
    tuner: &Tuner,
    base: &PlannerParams,
    ranges: &[ParamRange],
    budget: usize,
    progress: &indicatif::ProgressBar,
) -> Result<Vec<Evaluated>> {
    let d = ranges.len();
    let mut all: Vec<Evaluated> = Vec::new();
    // The default, then the initial simplex: the start (the default clamped into the box) and a
    // quarter range along each axis (backwards when that leaves the box).
    let start: Vec<f64> = ranges.iter().map(|r| r.unit_of(base.get(r.name).unwrap_or(r.lo))).collect();
    let mut pts: Vec<Vec<f64>> = vec![start.clone()];
    for i in 0..d {
        let mut p = start.clone();
        p[i] = if p[i] + 0.25 <= 1.0 { p[i] + 0.25 } else { p[i] - 0.25 };
        pts.push(p);
    }
    let mut batch = vec![base.clone()];
    for p in &pts {
        batch.push(candidate(base, ranges, p)?);
    }
    let first = tuner.evaluate_batch(&batch, 0, progress)?;
    let mut simplex: Vec<(Vec<f64>, f64)> = pts.into_iter().zip(first[1..].iter().map(|e| e.score)).collect();
    all.extend(first);
    let clamp = |v: Vec<f64>| v.into_iter().map(|x| x.clamp(0.0, 1.0)).collect::<Vec<f64>>();
    while all.len() < budget + 1 {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let worst = simplex[d].clone();
        let centroid: Vec<f64> = (0..d).map(|k| simplex[..d].iter().map(|p| p.0[k]).sum::<f64>() / d as f64).collect();
        let along = |t: f64| clamp((0..d).map(|k| centroid[k] + t * (worst.0[k] - centroid[k])).collect());
        // Reflection, expansion, outside and inside contraction.
        let trials = [along(-1.0), along(-2.0), along(-0.5), along(0.5)];
        let left = budget + 1 - all.len();
        let n = trials.len().min(left);
        let batch = trials[..n].iter().map(|u| candidate(base, ranges, u)).collect::<Result<Vec<_>>>()?;
        let ev = tuner.evaluate_batch(&batch, all.len(), progress)?;
        let f: Vec<f64> = ev.iter().map(|e| e.score).collect();
        all.extend(ev);
        if n < trials.len() {
            break;
        }
        let (best, second_worst) = (simplex[0].1, simplex[d - 1].1);
        let (fr, fe, foc, fic) = (f[0], f[1], f[2], f[3]);
        if fr < best {
            simplex[d] = if fe < fr { (trials[1].clone(), fe) } else { (trials[0].clone(), fr) };
        } else if fr < second_worst {
            simplex[d] = (trials[0].clone(), fr);
        } else if fr < worst.1 && foc <= fr {
            simplex[d] = (trials[2].clone(), foc);
        } else if fr >= worst.1 && fic < worst.1 {
            simplex[d] = (trials[3].clone(), fic);
        } else {
            // Shrink towards the best point.
            let b = simplex[0].0.clone();
            let shrunk: Vec<Vec<f64>> =
                simplex[1..].iter().map(|p| clamp((0..d).map(|k| b[k] + 0.5 * (p.0[k] - b[k])).collect())).collect();
            let left = budget + 1 - all.len();
            let m = shrunk.len().min(left);
            let batch = shrunk[..m].iter().map(|u| candidate(base, ranges, u)).collect::<Result<Vec<_>>>()?;
            let ev = tuner.evaluate_batch(&batch, all.len(), progress)?;
            for (j, e) in ev.iter().enumerate() {
                simplex[j + 1] = (shrunk[j].clone(), e.score);
            }
            all.extend(ev);
        }
        // A simplex collapsed onto one point has nothing left to search.
        let spread = (0..d)
            .map(|k| {
                let v: Vec<f64> = simplex.iter().map(|p| p.0[k]).collect();
                v.iter().cloned().fold(f64::NEG_INFINITY, f64::max) - v.iter().cloned().fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max);
        if spread < 1e-3 {
            break;
        }
    }
    Ok(all)
}

/// The input configuration's text with the `[planner]` keys that differ between `base` and
/// `best` set to `best`'s values; everything else (comments, order, other keys) is kept.
pub fn edit_config(input: &str, base: &PlannerParams, best: &PlannerParams) -> Result<String> {
    let mut doc: toml_edit::DocumentMut = input.parse().context("the input configuration is not valid TOML")?;
    for name in PlannerParams::NAMES {
        let (a, b) = (base.get(name), best.get(name));
        if a == b {
            continue;
        }
        let Some(v) = b else { continue };
        if doc.get("planner").is_none() {
            // After the document's trailing comments, so the input stays a prefix of the output.
            let trailing = doc.trailing().as_str().unwrap_or("").to_string();
            doc.set_trailing("");
            let mut t = toml_edit::Table::new();
            t.decor_mut().set_prefix(format!(
                "{trailing}\n# Planner parameters (cbrc_planner::PlannerParams; written by cbrc tune).\n"
            ));
            doc.insert("planner", toml_edit::Item::Table(t));
        }
        let table = doc["planner"].as_table_like_mut().ok_or_else(|| anyhow!("[planner] is not a table"))?;
        let item = if PlannerParams::is_integer(name) { toml_edit::value(v as i64) } else { toml_edit::value(v) };
        match table.get_mut(name) {
            Some(old) => {
                // Keep the comment and spacing around the old value.
                let decor = old.as_value().map(|x| x.decor().clone());
                *old = item;
                if let (Some(d), Some(val)) = (decor, old.as_value_mut()) {
                    *val.decor_mut() = d;
                }
            }
            None => {
                table.insert(name, item);
            }
        }
    }
    Ok(doc.to_string())
}

fn entry(e: &Evaluated) -> serde_json::Value {
    json!({
        "params": e.params,
        "score": e.score,
        "objective": e.objective,
        "feasible": e.feasible,
        "duration_s_mean": e.agg.duration_s_mean,
        "residual_swing_m_max": e.agg.residual_swing_m_max,
        "min_tension_margin_n": e.agg.min_tension_margin_n,
        "peak_tension_n": e.agg.peak_tension_n,
        "failures": e.agg.failures,
        "slack_events": e.agg.slack_events,
        "moves": e.agg.moves,
    })
}

fn progress_bar(total: u64, hidden: bool) -> indicatif::ProgressBar {
    if hidden || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let pb = indicatif::ProgressBar::new(total);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{spinner} [{elapsed_precise}] {wide_bar} {pos}/{len} candidates, ETA {eta}",
    ) {
        pb.set_style(style);
    }
    pb
}

/// The available parallelism, or `jobs` checked.
pub fn jobs_of(jobs: Option<usize>) -> Result<usize> {
    match jobs {
        None => Ok(std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)),
        Some(j) if (1..=256).contains(&j) => Ok(j),
        Some(j) => bail!("--jobs {j}: allowed 1 to 256"),
    }
}

/// The checks of `--plot` and `--out` before the search: writable, neither the `--moves` file,
/// the plot not the `--config` file (which `--out` may update in place), not the same file.
fn check_outputs(a: &TuneArgs) -> Result<()> {
    use crate::outputs::{check_distinct_outputs, check_not_input, check_output_path};
    let moves: Vec<(&str, &Path)> = a.moves.as_deref().map(|m| ("the --moves file", m)).into_iter().collect();
    let mut inputs = moves.clone();
    inputs.extend(a.config.as_deref().map(|c| ("the --config file", c)));
    if let Some(p) = &a.plot {
        crate::outputs::check_svg_name("--plot", p)?;
        check_output_path("--plot", p)?;
        check_not_input("--plot", p, &inputs)?;
    }
    if let Some(p) = &a.out {
        check_output_path("--out", p)?;
        check_not_input("--out", p, &moves)?;
    }
    if let (Some(plot), Some(out)) = (&a.plot, &a.out) {
        check_distinct_outputs(&[("--plot", plot), ("--out", out)])?;
    }
    Ok(())
}

/// `cbrc tune`.
pub fn run(a: &TuneArgs) -> Result<()> {
    check_outputs(a)?;
    let text = match &a.config {
        Some(p) => crate::config_file::read_text(p)?,
        None => cbrc_model::config::PROTOTYPE_TOML.to_string(),
    };
    let source = a.config.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "<prototype>".into());
    let cfg = CraneConfig::from_toml(&text, &source)?;
    let base = PlannerParams::from_config(&cfg).map_err(|e| anyhow!("{source}: {e}"))?;
    let moves = load_moves(a.moves.as_deref(), &cfg)?;
    let ranges: Vec<ParamRange> = if a.params.is_empty() {
        DEFAULT_PARAMS.iter().map(|&(name, lo, hi, n)| ParamRange { name, lo, hi, n }).collect()
    } else {
        a.params.iter().map(|s| ParamRange::parse(s)).collect::<Result<_>>()?
    };
    for (i, r) in ranges.iter().enumerate() {
        if ranges[..i].iter().any(|q| q.name == r.name) {
            bail!("--param {}: given twice", r.name);
        }
    }
    let objective = Objective::parse(&a.objective)?;
    let mode: PlanMode = a.mode.parse().map_err(|e: String| anyhow!("--mode: {e}"))?;
    if !mode.uses_qp() {
        bail!("--mode {mode}: the planner parameters only act in the QP modes: allowed swing-free, robust");
    }
    let mut length_scales = vec![1.0];
    if let Some(pct) = a.robust {
        if !(pct.is_finite() && pct > 0.0 && pct <= 50.0) {
            bail!("--robust {}: allowed (0, 50] percent", Num(pct));
        }
        length_scales.extend([1.0 - pct / 100.0, 1.0 + pct / 100.0]);
    }
    if !(a.max_residual_mm.is_finite() && a.max_residual_mm > 0.0 && a.max_residual_mm <= 1000.0) {
        bail!("--max-residual-mm {}: allowed (0, 1000]", Num(a.max_residual_mm));
    }
    let min_margin_n = a.min_margin_n.unwrap_or(-cfg.limits.tension_min_n);
    if !(min_margin_n.is_finite() && (-100.0..=100.0).contains(&min_margin_n)) {
        bail!("--min-margin-n {}: allowed [-100, 100]", Num(min_margin_n));
    }
    let tuner = Tuner {
        cfg: &cfg,
        moves: &moves,
        mode,
        seed: a.seed,
        length_scales,
        objective,
        max_residual_m: a.max_residual_mm * 1e-3,
        min_margin_n,
        jobs: jobs_of(a.jobs)?,
    };
    let pb = progress_bar(0, a.json);
    let out = search(&tuner, &base, &ranges, a.search, a.budget, &pb)?;
    pb.finish_and_clear();
    let ranked = out.ranked();
    let default = out.all.first().ok_or_else(|| anyhow!("nothing was evaluated"))?;
    let best = ranked[0];
    let pareto = out.pareto();
    // Write the files, then print the results whatever happened to them (nothing of a long run is
    // lost), then report the first failure.
    let mut failure: Option<anyhow::Error> = None;
    let plot_written = match &a.plot {
        Some(p) => match crate::outputs::write_output(p, || write_plot(p, &out, default, best, &pareto)) {
            Ok(()) => true,
            Err(e) => {
                failure = Some(e.context("--plot not written (the results are printed on stdout)"));
                false
            }
        },
        None => false,
    };
    let out_written = match &a.out {
        Some(p) => match crate::outputs::write_output(p, || write_config(p, &text, &base, &best.params)) {
            Ok(()) => true,
            Err(e) => {
                failure = failure.or(Some(e.context("--out not written (the results are printed on stdout)")));
                false
            }
        },
        None => false,
    };
    // The improvement on the objective itself (not on the penalized score).
    let improvement_pct = if default.objective.is_finite() && default.objective.abs() > 0.0 {
        100.0 * (default.objective - best.objective) / default.objective.abs()
    } else {
        f64::NAN
    };
    if a.json {
        println!(
            "{}",
            json!({
                "evaluated": out.all.len(),
                "tuned": ranges.iter().map(|r| json!({"name": r.name, "lo": r.lo, "hi": r.hi, "n": r.n})).collect::<Vec<_>>(),
                "search": format!("{:?}", a.search).to_lowercase(),
                "objective": a.objective,
                "moves": moves.len(),
                "robust_pct": a.robust,
                "seed": a.seed,
                "jobs": tuner.jobs,
                "default": entry(default),
                "best": entry(best),
                "objective_improvement_pct": if improvement_pct.is_finite() { json!(improvement_pct) } else { json!(null) },
                "pareto": pareto.iter().map(|e| entry(e)).collect::<Vec<_>>(),
                "elapsed_s": out.elapsed_s,
                "candidates_per_s": out.all.len() as f64 / out.elapsed_s.max(1e-9),
            })
        );
    } else {
        print_table(&ranges, &ranked, default);
        println!(
            "\n{} on {}{} in {:.1} s ({:.2} candidates/s, {})",
            cbrc_model::num::count(out.all.len(), "candidate"),
            cbrc_model::num::count(moves.len(), "move"),
            a.robust.map(|p| format!(" x 3 plants (pendulum +-{p} %)")).unwrap_or_default(),
            out.elapsed_s,
            out.all.len() as f64 / out.elapsed_s.max(1e-9),
            cbrc_model::num::count(tuner.jobs, "job")
        );
        println!(
            "best (#{}) against the input configuration: objective {} {:.4} -> {:.4} ({improvement_pct:.1} % better), {} -> {}; failed moves {} -> {}, mean duration {:.3} -> {:.3} s, residual swing {:.2} -> {:.2} mm, tension margin {:.3} -> {:.3} N",
            best.index,
            a.objective,
            default.objective,
            best.objective,
            if default.feasible { "feasible" } else { "infeasible" },
            if best.feasible { "feasible" } else { "infeasible" },
            default.agg.failures,
            best.agg.failures,
            default.agg.duration_s_mean,
            best.agg.duration_s_mean,
            default.agg.residual_swing_m_max * 1e3,
            best.agg.residual_swing_m_max * 1e3,
            default.agg.min_tension_margin_n,
            best.agg.min_tension_margin_n,
        );
        print_moves(default, best);
        if best.index != default.index && best.score == default.score {
            println!(
                "tied with the input configuration on the objective: #{} was chosen for its residual swing, then its tension margin",
                best.index
            );
        }
        if !best.feasible {
            println!(
                "no candidate met the limits (residual <= {} mm, margin >= {min_margin_n} N, no failed move, no slack)",
                a.max_residual_mm
            );
        }
        if let (Some(p), true) = (&a.out, out_written) {
            println!("wrote {}", p.display());
        }
        if let (Some(p), true) = (&a.plot, plot_written) {
            println!("wrote {}", p.display());
        }
    }
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// Writes the input configuration `text` with `best`'s changed `[planner]` keys to `path`,
/// checked to load and give back `best`.
fn write_config(path: &Path, text: &str, base: &PlannerParams, best: &PlannerParams) -> Result<()> {
    let edited = edit_config(text, base, best)?;
    // What is written must load, and give back the best parameters.
    let back = CraneConfig::from_toml(&edited, &path.display().to_string())?;
    if PlannerParams::from_config(&back).map_err(|e| anyhow!("{e}"))? != *best {
        bail!("internal error: the written configuration does not give back the chosen parameters");
    }
    std::fs::write(path, edited).map_err(|e| crate::SystemError(format!("cannot write {}: {e}", path.display())))?;
    Ok(())
}

fn print_table(ranges: &[ParamRange], ranked: &[&Evaluated], default: &Evaluated) {
    let mut head = format!("{:>4} {:>4}", "rank", "#");
    for r in ranges {
        head += &format!(" {:>18}", r.name);
    }
    head += &format!(
        " {:>10} {:>4} {:>8} {:>9} {:>8} {:>9} {:>5}",
        "score", "ok", "T mean s", "resid mm", "peak N", "margin N", "fail"
    );
    println!("{head}");
    let row = |rank: String, e: &Evaluated| {
        let mut s = format!("{rank:>4} {:>4}", e.index);
        for r in ranges {
            s += &format!(" {:>18}", e.params.get(r.name).map(|v| format!("{v}")).unwrap_or_default());
        }
        s += &format!(
            " {:>10.4} {:>4} {:>8.3} {:>9.3} {:>8.2} {:>9.3} {:>5}",
            e.score,
            if e.feasible { "yes" } else { "no" },
            e.agg.duration_s_mean,
            e.agg.residual_swing_m_max * 1e3,
            e.agg.peak_tension_n,
            e.agg.min_tension_margin_n,
            e.agg.failures
        );
        s
    };
    for (i, e) in ranked.iter().take(15).enumerate() {
        println!("{}", row((i + 1).to_string(), e));
    }
    if ranked.len() > 15 {
        println!("  ... {} more", ranked.len() - 15);
    }
    let pos = ranked.iter().position(|e| e.index == default.index).map(|p| p + 1).unwrap_or(0);
    println!("{}   (the input configuration)", row(format!("{pos}"), default));
}

/// The nominal run's moves of the input configuration and of the best candidate side by side.
fn print_moves(default: &Evaluated, best: &Evaluated) {
    println!("\nper move (nominal plant): input configuration -> best");
    println!("{:<22} {:>17} {:>19} {:>19}", "move", "duration s", "residual mm", "margin N");
    let cell = |m: &MoveScore, f: &dyn Fn(&MoveScore) -> f64, scale: f64| {
        if m.error.is_some() {
            "failed".to_string()
        } else {
            format!("{:.3}", f(m) * scale)
        }
    };
    for (a, b) in default.agg.moves.iter().zip(&best.agg.moves) {
        println!(
            "{:<22} {:>8} -> {:<6} {:>9} -> {:<6} {:>9} -> {:<6}",
            a.name,
            cell(a, &|m| m.duration_s, 1.0),
            cell(b, &|m| m.duration_s, 1.0),
            cell(a, &|m| m.residual_swing_m, 1e3),
            cell(b, &|m| m.residual_swing_m, 1e3),
            cell(a, &|m| m.min_tension_margin_n, 1.0),
            cell(b, &|m| m.min_tension_margin_n, 1.0),
        );
    }
    for (which, e) in [("input configuration", default), ("best", best)] {
        for m in e.agg.moves.iter().filter(|m| m.error.is_some()) {
            println!("  {which}: {} failed: {}", m.name, m.error.as_deref().unwrap_or_default());
        }
    }
}

fn write_plot(path: &Path, out: &Outcome, default: &Evaluated, best: &Evaluated, pareto: &[&Evaluated]) -> Result<()> {
    use plotters::prelude::*;
    let pt = |e: &Evaluated| (e.agg.duration_s_mean, e.agg.residual_swing_m_max * 1e3);
    let pts: Vec<(f64, f64)> = out.all.iter().map(pt).filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, 0.0f64, f64::NEG_INFINITY);
    for p in &pts {
        x0 = x0.min(p.0);
        x1 = x1.max(p.0);
        y0 = y0.min(p.1);
        y1 = y1.max(p.1);
    }
    if !x0.is_finite() {
        (x0, x1, y1) = (0.0, 1.0, 1.0);
    }
    let (dx, dy) = ((x1 - x0).max(1e-3) * 0.08, (y1 - y0).max(1e-3) * 0.08);
    let draw = || -> Result<(), String> {
        let root = SVGBackend::new(path, (900, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let mut chart = ChartBuilder::on(&root)
            .caption("cbrc tune: mean move duration against worst residual swing", ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(48)
            .y_label_area_size(70)
            .build_cartesian_2d((x0 - dx)..(x1 + dx), (y0 - dy).max(0.0)..(y1 + dy))
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("mean move duration (s)")
            .y_desc("worst residual swing (mm)")
            .draw()
            .map_err(|e| e.to_string())?;
        let grey = RGBColor(150, 150, 150);
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, grey.filled())))
            .map_err(|e| e.to_string())?
            .label("candidate")
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, grey.filled()));
        let front: Vec<(f64, f64)> = pareto.iter().map(|e| pt(e)).collect();
        chart
            .draw_series(LineSeries::new(front.clone(), RED.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label("Pareto front")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        chart.draw_series(front.iter().map(|&p| Circle::new(p, 5, RED.filled()))).map_err(|e| e.to_string())?;
        let d = pt(default);
        chart
            .draw_series(std::iter::once(TriangleMarker::new(d, 9, BLUE.filled())))
            .map_err(|e| e.to_string())?
            .label("input configuration")
            .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLUE.filled()));
        let b = pt(best);
        chart
            .draw_series(std::iter::once(Cross::new(b, 9, GREEN.stroke_width(3))))
            .map_err(|e| e.to_string())?
            .label("best")
            .legend(|(x, y)| Cross::new((x + 10, y), 6, GREEN.stroke_width(3)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
        Ok(())
    };
    draw().map_err(|e| crate::SystemError(format!("cannot write plot {}: {e}", path.display())))?;
    Ok(())
}

/// `cbrc bench tune`.
#[derive(Debug, clap::Args)]
pub struct BenchTuneArgs {
    /// Crane configuration (TOML); default: the embedded prototype.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Candidates to evaluate (random around the default parameter set). Range 1 to 1000.
    #[arg(long, default_value_t = 8)]
    pub candidates: usize,
    /// Worker threads; default: the available parallelism.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// `cbrc bench tune`: candidates evaluated per second on the default move set.
pub fn bench(a: &BenchTuneArgs) -> Result<()> {
    if !(1..=1000).contains(&a.candidates) {
        bail!("--candidates {}: allowed 1 to 1000", a.candidates);
    }
    let cfg = crate::config_file::load(a.config.as_deref())?;
    let base = PlannerParams::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
    let moves = crate::moves::default_moves(&cfg);
    let jobs = jobs_of(a.jobs)?;
    let tuner = Tuner {
        cfg: &cfg,
        moves: &moves,
        mode: PlanMode::SwingFree,
        seed: 1,
        length_scales: vec![1.0],
        objective: Objective::Time,
        max_residual_m: 2e-3,
        min_margin_n: -cfg.limits.tension_min_n,
        jobs,
    };
    let ranges: Vec<ParamRange> =
        DEFAULT_PARAMS.iter().map(|&(name, lo, hi, n)| ParamRange { name, lo, hi, n }).collect();
    let mut rng = SplitMix64(7);
    let batch = (0..a.candidates)
        .map(|_| candidate(&base, &ranges, &ranges.iter().map(|_| rng.unit()).collect::<Vec<_>>()))
        .collect::<Result<Vec<_>>>()?;
    let load_before = load_average();
    let t0 = Instant::now();
    let ev = tuner.evaluate_batch(&batch, 0, &indicatif::ProgressBar::hidden())?;
    let wall = t0.elapsed().as_secs_f64();
    let load_after = load_average();
    let sim_s: f64 = ev.iter().map(|e| e.agg.simulated_s).sum();
    let rate = a.candidates as f64 / wall;
    if a.json {
        println!(
            "{}",
            json!({
                "candidates": a.candidates, "moves": moves.len(), "jobs": jobs, "wall_s": wall,
                "candidates_per_s": rate, "simulated_s_per_candidate": sim_s / a.candidates as f64,
                "realtime_factor": sim_s / wall, "load_average_1min_before": load_before,
                "load_average_1min_after": load_after,
            })
        );
    } else {
        println!(
            "tune: {rate:.2} candidates/s ({} x {}, {:.1} simulated s each, {}, {:.0}x real time over all jobs; load average {:.2} before, {:.2} after)",
            cbrc_model::num::count(a.candidates, "candidate"),
            cbrc_model::num::count(moves.len(), "move"),
            sim_s / a.candidates as f64,
            cbrc_model::num::count(jobs, "job"),
            sim_s / wall,
            load_before,
            load_after
        );
    }
    Ok(())
}

/// The 1-minute load average (NaN where `/proc/loadavg` is missing).
fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn param_ranges_parse_and_errors_name_what_is_allowed() {
        let r = ParamRange::parse("swing_max_rad=0.05:0.3:6").unwrap();
        assert_eq!((r.name, r.lo, r.hi, r.n), ("swing_max_rad", 0.05, 0.3, 6));
        assert_eq!(ParamRange::parse("planner.grid_steps=20:60").unwrap().n, 4);
        let e = ParamRange::parse("swing=0:1").unwrap_err().to_string();
        assert!(e.contains("unknown parameter") && e.contains("swing_max_rad"), "{e}");
        let e = ParamRange::parse("swing_max_rad=0.1:0.9").unwrap_err().to_string();
        assert!(e.contains("(0, 0.6]"), "{e}");
        let e = ParamRange::parse("swing_max_rad=0.3:0.1").unwrap_err().to_string();
        assert!(e.contains("LO must be below HI"), "{e}");
        let e = ParamRange::parse("grid_steps=20.5:40").unwrap_err().to_string();
        assert!(e.contains("whole"), "{e}");
        assert!(ParamRange::parse("swing_max_rad=0.1:0.2:1").unwrap_err().to_string().contains("2 to 50"));
        assert!(ParamRange::parse("swing_max_rad").unwrap_err().to_string().contains("NAME=LO:HI"));
    }

    #[test]
    fn objectives_parse() {
        assert_eq!(Objective::parse("time").unwrap(), Objective::Time);
        assert_eq!(
            Objective::parse("weighted:time=1,swing=0.5").unwrap(),
            Objective::Weighted { time: 1.0, swing: 0.5, margin: 0.0 }
        );
        assert!(Objective::parse("fast").unwrap_err().to_string().contains("allowed time, swing"));
        assert!(Objective::parse("weighted:speed=1").unwrap_err().to_string().contains("unknown term"));
        assert!(Objective::parse("weighted:time=0").unwrap_err().to_string().contains("every weight is 0"));
        for empty in ["weighted:", "weighted:,"] {
            let e = Objective::parse(empty).unwrap_err().to_string();
            assert!(e.contains("is empty") && e.contains("weighted:time=A,swing=B,margin=C"), "{e}");
        }
    }

    #[test]
    fn rounding_keeps_four_digits() {
        assert_eq!(round_param("swing_max_rad", 0.133333333), 0.1333);
        assert_eq!(round_param("swing_max_rad", 0.1 + 0.2), 0.3);
        assert_eq!(round_param("residual_tol_m", 0.00102500001), 0.001025);
        assert_eq!(round_param("grid_steps", 33.4), 33.0);
    }

    #[test]
    fn the_written_config_changes_only_the_tuned_keys() {
        let base = PlannerParams::default();
        let mut best = base.clone();
        best.swing_max_rad = 0.1333;
        best.grid_steps = 30;
        let text = cbrc_model::config::PROTOTYPE_TOML;
        let out = edit_config(text, &base, &best).unwrap();
        assert!(out.starts_with(text), "the input is kept as it was, the table appended");
        let added = &out[text.len()..];
        assert!(
            added.contains("[planner]")
                && added.contains("swing_max_rad = 0.1333")
                && added.contains("grid_steps = 30")
        );
        assert_eq!(added.lines().filter(|l| l.contains(" = ")).count(), 2, "{added}");
        let cfg = CraneConfig::from_toml(&out, "out").unwrap();
        assert_eq!(PlannerParams::from_config(&cfg).unwrap(), best);
        // An existing key is edited in place, its comment kept.
        let with = format!("{text}\n[planner]\n# the bound\nswing_max_rad = 0.05 # rad\ntime_tol_s = 0.01\n");
        let base2 = PlannerParams::from_config(&CraneConfig::from_toml(&with, "w").unwrap()).unwrap();
        let mut best2 = base2.clone();
        best2.swing_max_rad = 0.25;
        let out2 = edit_config(&with, &base2, &best2).unwrap();
        assert_eq!(out2, with.replace("swing_max_rad = 0.05 # rad", "swing_max_rad = 0.25 # rad"));
    }

    #[test]
    fn pareto_front_is_the_non_dominated_set() {
        let mk = |i: usize, t: f64, r: f64, failures: usize| Evaluated {
            index: i,
            params: PlannerParams { time_tol_s: 0.001 * (i + 1) as f64, ..Default::default() },
            agg: Aggregate {
                duration_s_mean: t,
                residual_swing_m_max: r,
                peak_tension_n: 1.0,
                min_tension_margin_n: 0.1,
                failures,
                slack_events: 0,
                simulated_s: 1.0,
                moves: Vec::new(),
            },
            feasible: failures == 0,
            score: t,
            objective: t,
        };
        let out = Outcome {
            all: vec![
                mk(0, 2.0, 1e-3, 0),
                mk(1, 1.5, 2e-3, 0),
                mk(2, 1.8, 2e-3, 0),
                mk(3, 1.0, 1e-4, 1),
                mk(4, 2.5, 5e-4, 0),
            ],
            elapsed_s: 1.0,
        };
        let f: Vec<usize> = out.pareto().iter().map(|e| e.index).collect();
        // Brute force: a point is on the front when no other point is at least as good on both and better on one.
        let ok: Vec<&Evaluated> = out.all.iter().filter(|e| e.agg.failures == 0).collect();
        let brute: Vec<usize> = {
            let mut v: Vec<&Evaluated> = ok
                .iter()
                .copied()
                .filter(|a| {
                    !ok.iter().any(|b| {
                        b.agg.duration_s_mean <= a.agg.duration_s_mean
                            && b.agg.residual_swing_m_max <= a.agg.residual_swing_m_max
                            && b.index != a.index
                            && (b.agg.duration_s_mean, b.agg.residual_swing_m_max)
                                != (a.agg.duration_s_mean, a.agg.residual_swing_m_max)
                    })
                })
                .collect();
            v.sort_by(|a, b| a.agg.duration_s_mean.total_cmp(&b.agg.duration_s_mean));
            v.iter().map(|e| e.index).collect()
        };
        assert_eq!(f, vec![1, 0, 4]);
        assert_eq!(f, brute);
    }
}
