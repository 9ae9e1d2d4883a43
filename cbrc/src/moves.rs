//! Move sets for `cbrc tune`: the TOML moves file (`docs/moves.md`) and the default set.
//!
//! A moves file is a sequence of `[[move]]` tables, each with a goal `to = [x, y]` (m, crane
//! frame) and optionally a start `from = [x, y]` (default: where the previous move ended; the
//! first move needs one) and a `name`. Unknown keys are refused; every point must lie inside
//! the configuration's working range; errors name the move and the allowed range.
//!
//! The default set ([`default_moves`]) is given as fractions of each axis' half working
//! range around its centre, so it follows the configuration; for the prototype it is
//! `config/moves-default.toml` (a test keeps the two equal).

use cbrc_model::config::{Axis, CraneConfig};
use serde::Deserialize;
use thiserror::Error;

/// Most moves in one file.
pub const MAX_MOVES: usize = 200;

/// One move of a set, in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct Move {
    /// Name (from the file, or `move N`).
    pub name: String,
    /// Start `(x, y)` (m).
    pub from_m: [f64; 2],
    /// Goal `(x, y)` (m).
    pub to_m: [f64; 2],
}

/// A moves file that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MovesError {
    /// TOML syntax, unknown key, wrong type.
    #[error("moves file {file}: {message}")]
    Parse {
        /// The file.
        file: String,
        /// The parser's message (names the key).
        message: String,
    },
    /// No moves, or too many.
    #[error("moves file {file}: {count} moves: allowed 1 to {MAX_MOVES} [[move]] tables")]
    Count {
        /// The file.
        file: String,
        /// How many it has.
        count: usize,
    },
    /// The first move has no `from`.
    #[error("moves file {file}: move {name:?} (#1) has no `from`: the first move needs a start")]
    NoStart {
        /// The file.
        file: String,
        /// The move's name.
        name: String,
    },
    /// A point outside the working range.
    #[error(
        "moves file {file}: move {name:?} (#{index}): {which} {axis} = {} m is outside the working range [{}, {}] m \
         of axis {axis}",
        cbrc_model::num::Num(*.value_m),
        cbrc_model::num::Num(*.min_m),
        cbrc_model::num::Num(*.max_m)
    )]
    Outside {
        /// The file.
        file: String,
        /// The move's name.
        name: String,
        /// 1-based index.
        index: usize,
        /// `from` or `to`.
        which: &'static str,
        /// Axis name.
        axis: &'static str,
        /// The value (m).
        value_m: f64,
        /// Range (m).
        min_m: f64,
        /// Range (m).
        max_m: f64,
    },
    /// A move that goes nowhere.
    #[error("moves file {file}: move {name:?} (#{index}) starts where it ends ({x_m}, {y_m}) m: a move must go somewhere (at least 1 mm)")]
    Empty {
        /// The file.
        file: String,
        /// The move's name.
        name: String,
        /// 1-based index.
        index: usize,
        /// Position (m).
        x_m: f64,
        /// Position (m).
        y_m: f64,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MovesFile {
    /// The moves, in order.
    #[serde(rename = "move", default)]
    moves: Vec<MoveEntry>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MoveEntry {
    name: Option<String>,
    #[serde(default, deserialize_with = "optional_point")]
    from: Option<[f64; 2]>,
    #[serde(deserialize_with = "point")]
    to: [f64; 2],
}

/// A position `[x, y]` (m): exactly two numbers (an array of another length is refused, not
/// cut to two).
fn point<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    let v: Vec<f64> = Deserialize::deserialize(d)?;
    match v[..] {
        [x, y] => Ok([x, y]),
        _ => Err(serde::de::Error::custom(format!(
            "a position is [x, y] in m, two numbers; got {} number{}",
            v.len(),
            if v.len() == 1 { "" } else { "s" }
        ))),
    }
}

fn optional_point<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<[f64; 2]>, D::Error> {
    point(d).map(Some)
}

/// Parses and validates a moves file's text against the working range of `cfg`.
pub fn parse_moves(text: &str, file: &str, cfg: &CraneConfig) -> Result<Vec<Move>, MovesError> {
    let f: MovesFile = toml::from_str(text).map_err(|e| {
        let line = e.span().map(|s| cbrc_model::config::line_of_offset(text, s.start));
        let msg = e.message().lines().next().unwrap_or("invalid moves file").to_string();
        MovesError::Parse {
            file: file.to_string(),
            message: match line {
                Some(l) => format!("line {l}: {msg}; a move has the keys name, from = [x, y], to = [x, y] (m)"),
                None => format!("{msg}; a move has the keys name, from = [x, y], to = [x, y] (m)"),
            },
        }
    })?;
    if f.moves.is_empty() || f.moves.len() > MAX_MOVES {
        return Err(MovesError::Count { file: file.to_string(), count: f.moves.len() });
    }
    let mut out: Vec<Move> = Vec::with_capacity(f.moves.len());
    for (i, m) in f.moves.into_iter().enumerate() {
        let name = m.name.unwrap_or_else(|| format!("move {}", i + 1));
        let from_m = match (m.from, out.last()) {
            (Some(p), _) => p,
            (None, Some(prev)) => prev.to_m,
            (None, None) => return Err(MovesError::NoStart { file: file.to_string(), name }),
        };
        let mv = Move { name, from_m, to_m: m.to };
        check_move(&mv, i + 1, file, cfg)?;
        out.push(mv);
    }
    Ok(out)
}

/// Checks one move against the working range.
pub fn check_move(mv: &Move, index: usize, file: &str, cfg: &CraneConfig) -> Result<(), MovesError> {
    for (which, p) in [("from", mv.from_m), ("to", mv.to_m)] {
        for (i, axis) in [Axis::X, Axis::Y].into_iter().enumerate() {
            let m = cfg.modules.get(axis);
            let v = p[i];
            if !(v.is_finite() && v >= m.working_min_m && v <= m.working_max_m) {
                return Err(MovesError::Outside {
                    file: file.to_string(),
                    name: mv.name.clone(),
                    index,
                    which,
                    axis: axis.name(),
                    value_m: v,
                    min_m: m.working_min_m,
                    max_m: m.working_max_m,
                });
            }
        }
    }
    let d = (mv.to_m[0] - mv.from_m[0]).hypot(mv.to_m[1] - mv.from_m[1]);
    if d < 1e-3 {
        return Err(MovesError::Empty {
            file: file.to_string(),
            name: mv.name.clone(),
            index,
            x_m: mv.from_m[0],
            y_m: mv.from_m[1],
        });
    }
    Ok(())
}

/// The default set as `(name, goal fractions)`, chained from [`DEFAULT_START`]: long
/// diagonals across the whole area, both span ends of both axes (where the tensions are
/// critical), single-axis moves, a short move and a return to the centre. Fractions of the
/// half working range of each axis around its centre (−1 … 1).
pub const DEFAULT_SET: [(&str, [f64; 2]); 8] = [
    ("diagonal", [0.86, 0.86]),
    ("single axis y", [0.86, -0.86]),
    ("diagonal back", [-0.86, 0.86]),
    ("medium y", [-0.86, 0.0]),
    ("x span end to end", [1.0, 0.0]),
    ("to the y span end", [0.0, 1.0]),
    ("short", [0.06, 0.94]),
    ("to the centre", [0.0, 0.0]),
];

/// Start of the default set (fractions).
pub const DEFAULT_START: [f64; 2] = [-0.86, -0.86];

/// The default move set for a configuration (see [`DEFAULT_SET`]).
pub fn default_moves(cfg: &CraneConfig) -> Vec<Move> {
    let at = |f: [f64; 2]| {
        let c = |axis: Axis, f: f64| {
            let m = cfg.modules.get(axis);
            let mid = 0.5 * (m.working_min_m + m.working_max_m);
            let h = 0.5 * (m.working_max_m - m.working_min_m);
            // Rounded to 0.1 mm so the file form is exact.
            (((mid + f * h) * 1e4).round() * 1e-4).clamp(m.working_min_m, m.working_max_m)
        };
        [c(Axis::X, f[0]), c(Axis::Y, f[1])]
    };
    let mut from = at(DEFAULT_START);
    DEFAULT_SET
        .iter()
        .map(|(name, to)| {
            let to = at(*to);
            let m = Move { name: name.to_string(), from_m: from, to_m: to };
            from = to;
            m
        })
        .collect()
}

/// Reads a moves file, or the default set when there is none.
pub fn load_moves(path: Option<&std::path::Path>, cfg: &CraneConfig) -> anyhow::Result<Vec<Move>> {
    match path {
        None => Ok(default_moves(cfg)),
        Some(p) => {
            let text = crate::inputs::read_text(p, "moves file", "a TOML file", crate::inputs::MAX_MOVES_BYTES)?;
            Ok(parse_moves(&text, &p.display().to_string(), cfg)?)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = include_str!("../../config/moves-default.toml");

    #[test]
    fn the_shipped_default_file_is_the_default_set() {
        let cfg = CraneConfig::prototype();
        let file = parse_moves(SHIPPED, "moves-default.toml", &cfg).unwrap();
        let set = default_moves(&cfg);
        assert_eq!(file.len(), set.len());
        for (a, b) in file.iter().zip(&set) {
            assert_eq!(a.name, b.name);
            for i in 0..2 {
                assert!((a.from_m[i] - b.from_m[i]).abs() < 1e-12, "{a:?} {b:?}");
                assert!((a.to_m[i] - b.to_m[i]).abs() < 1e-12, "{a:?} {b:?}");
            }
        }
        // The set covers the workspace: both ends of both axes are reached.
        for i in 0..2 {
            let lo = set.iter().map(|m| m.to_m[i]).fold(f64::INFINITY, f64::min);
            let hi = set.iter().map(|m| m.to_m[i]).fold(f64::NEG_INFINITY, f64::max);
            assert!(lo <= -0.3 && hi >= 0.349, "axis {i}: {lo}..{hi}");
        }
    }

    #[test]
    fn errors_name_the_move_and_the_range() {
        let cfg = CraneConfig::prototype();
        let e = parse_moves("[[move]]\nname = \"far\"\nfrom = [0, 0]\nto = [0.5, 0]\n", "m.toml", &cfg)
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"far\"") && e.contains("x = 0.5") && e.contains("[-0.35, 0.35]"), "{e}");
        let e = parse_moves("[[move]]\nto = [0.1, 0]\n", "m.toml", &cfg).unwrap_err().to_string();
        assert!(e.contains("no `from`"), "{e}");
        let e =
            parse_moves("[[move]]\nfrom = [0, 0]\nto = [0.1, 0]\nspeed = 3\n", "m.toml", &cfg).unwrap_err().to_string();
        assert!(e.contains("speed") && e.contains("line"), "{e}");
        let e = parse_moves("", "m.toml", &cfg).unwrap_err().to_string();
        assert!(e.contains("0 moves"), "{e}");
        let e = parse_moves("[[move]]\nfrom = [0.1, 0]\nto = [0.1, 0]\n", "m.toml", &cfg).unwrap_err().to_string();
        assert!(e.contains("go somewhere"), "{e}");
        let ok =
            parse_moves("[[move]]\nfrom = [0, 0]\nto = [0.1, 0]\n[[move]]\nto = [0.1, 0.2]\n", "m.toml", &cfg).unwrap();
        assert_eq!(ok[1].from_m, [0.1, 0.0]);
        assert_eq!(ok[1].name, "move 2");
        // A position of three numbers was cut to two (tester, 2026-12-24).
        for text in ["[[move]]\nfrom = [0, 0]\nto = [0.1, 0.1, 0.1]\n", "[[move]]\nfrom = [0]\nto = [0.1, 0.1]\n"] {
            let e = parse_moves(text, "m.toml", &cfg).unwrap_err().to_string();
            assert!(e.contains("a position is [x, y] in m, two numbers; got") && e.contains("line"), "{e}");
        }
    }
}
