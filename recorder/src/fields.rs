//! Messages by field name: the flat column layout of a recorded message, computed from its
//! `shm-schema` field table, and the values of those columns read from a record's bytes.
//! `cbrc log export` and `cbrc log plot` use it, so every message type is exported and
//! plotted without per-type code.
//!
//! Columns are named by path: `t_ns`, `load_pos_m[0]`, `request.kind`, `reply.text`. Numeric
//! arrays become one column per element, byte arrays one text column, nested messages their
//! fields under a `name.` prefix. One array of nested messages (the knots of a trajectory) is
//! a *repeated* group: one row per element, up to the count in the field `n_<name>`.

use cbrc_shm_schema::{array_len_constant, fields_of};

use crate::wire::CDR_HEADER;

/// Why a layout could not be built or a record read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FieldError {
    /// The schema is not one of `shm-schema`'s messages.
    #[error("unknown schema {0:?}: not a cbrc message")]
    UnknownSchema(String),
    /// A field type the layout does not know.
    #[error("schema {schema}: field {field} has an unsupported type {ty}")]
    UnsupportedType {
        /// Schema.
        schema: String,
        /// Field.
        field: String,
        /// Its Rust type.
        ty: String,
    },
    /// A record whose length is not the message's size.
    #[error("{schema}: record of {got} bytes, expected {expected} (4 header + message)")]
    BadLength {
        /// Schema.
        schema: String,
        /// Record length.
        got: usize,
        /// Expected record length.
        expected: usize,
    },
    /// A record of the message's size that does not start with the CDR header.
    #[error("{schema}: record does not start with the CDR header 00 01 00 00 (found {found})")]
    BadHeader {
        /// Schema.
        schema: String,
        /// Its first bytes, in hex.
        found: String,
    },
}

/// The type of one column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    /// `u64`.
    U64,
    /// `i64`.
    I64,
    /// `f64`.
    F64,
    /// Zero-padded UTF-8 text of this many bytes.
    Text(usize),
}

impl Scalar {
    fn size(self) -> usize {
        match self {
            Scalar::Text(n) => n,
            _ => 8,
        }
    }
}

/// One column: its path, type and byte offset in the message (or in a repeated element).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Column {
    /// Path, e.g. `load_pos_m[0]`.
    pub name: String,
    /// Type.
    pub scalar: Scalar,
    /// Byte offset.
    pub offset: usize,
}

/// A repeated group: an array of nested messages, exported one row per element.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Repeated {
    /// The array field, e.g. `knots`.
    pub field: String,
    /// Offset of the first element in the message.
    pub offset: usize,
    /// Size of one element.
    pub stride: usize,
    /// Array length.
    pub len: usize,
    /// Index into [`Layout::columns`] of the count field `n_<field>`, if there is one.
    pub count_column: Option<usize>,
    /// The element's columns, named `<field>.<name>`, offsets relative to the element.
    pub columns: Vec<Column>,
}

/// The flat layout of a message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// Schema name.
    pub schema: String,
    /// Size of the message (without the 4-byte header).
    pub size: usize,
    /// The columns outside any repeated group.
    pub columns: Vec<Column>,
    /// The repeated group, if the message has one.
    pub repeated: Option<Repeated>,
}

/// One value read from a record.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// An unsigned integer.
    U64(u64),
    /// A signed integer.
    I64(i64),
    /// A float.
    F64(f64),
    /// Text.
    Text(String),
}

impl Value {
    /// The value as a number (text: `None`).
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::U64(v) => Some(*v as f64),
            Value::I64(v) => Some(*v as f64),
            Value::F64(v) => Some(*v),
            Value::Text(_) => None,
        }
    }
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::U64(v) => write!(f, "{v}"),
            Value::I64(v) => write!(f, "{v}"),
            // `{:?}` of f64 is the shortest text that reads back to the same bits.
            Value::F64(v) => write!(f, "{v:?}"),
            Value::Text(s) => write!(f, "{s}"),
        }
    }
}

/// `[T; N]` → `(T, N)` with `N` a number or a schema constant.
fn array_of(ty: &str) -> Option<(&str, usize)> {
    let inner = ty.strip_prefix('[')?.strip_suffix(']')?;
    let (elem, n) = inner.split_once(';')?;
    let n = n.trim();
    let len = n.parse().ok().or_else(|| array_len_constant(n))?;
    Some((elem.trim(), len))
}

fn scalar_of(ty: &str) -> Option<Scalar> {
    Some(match ty {
        "u64" => Scalar::U64,
        "i64" => Scalar::I64,
        "f64" => Scalar::F64,
        _ => return None,
    })
}

/// Appends the columns of message `schema` at `base` with `prefix`; returns the offset just past it.
fn flatten(
    schema: &str,
    prefix: &str,
    base: usize,
    columns: &mut Vec<Column>,
    repeated: &mut Option<Repeated>,
    allow_repeated: bool,
) -> Result<usize, FieldError> {
    let fields = fields_of(schema).ok_or_else(|| FieldError::UnknownSchema(schema.to_string()))?;
    let mut offset = base;
    for (field, ty) in fields {
        let ty = ty.replace(' ', "");
        let name = format!("{prefix}{field}");
        let unsupported =
            || FieldError::UnsupportedType { schema: schema.to_string(), field: name.clone(), ty: ty.clone() };
        if let Some(s) = scalar_of(&ty) {
            columns.push(Column { name, scalar: s, offset });
            offset += 8;
        } else if let Some((elem, len)) = array_of(&ty) {
            if elem == "u8" {
                columns.push(Column { name, scalar: Scalar::Text(len), offset });
                offset += len;
            } else if let Some(s) = scalar_of(elem) {
                for i in 0..len {
                    columns.push(Column { name: format!("{name}[{i}]"), scalar: s, offset: offset + 8 * i });
                }
                offset += 8 * len;
            } else if allow_repeated && repeated.is_none() {
                let mut elem_cols = Vec::new();
                let stride =
                    flatten(&format!("cbrc/{elem}"), &format!("{name}."), 0, &mut elem_cols, &mut None, false)?;
                let count_column = columns.iter().position(|c| c.name == format!("{prefix}n_{field}"));
                *repeated = Some(Repeated { field: name, offset, stride, len, count_column, columns: elem_cols });
                offset += stride * len;
            } else {
                return Err(unsupported());
            }
        } else if fields_of(&format!("cbrc/{ty}")).is_some() {
            offset = flatten(&format!("cbrc/{ty}"), &format!("{name}."), offset, columns, repeated, false)?;
        } else {
            return Err(unsupported());
        }
    }
    Ok(offset)
}

impl Layout {
    /// The layout of the message with schema name `schema` (`cbrc/HalSteps`, ...).
    pub fn of(schema: &str) -> Result<Self, FieldError> {
        let mut columns = Vec::new();
        let mut repeated = None;
        let size = flatten(schema, "", 0, &mut columns, &mut repeated, true)?;
        Ok(Self { schema: schema.to_string(), size, columns, repeated })
    }

    /// The message bytes of a record (CDR header + message), checked for length.
    pub fn body<'a>(&self, record: &'a [u8]) -> Result<&'a [u8], FieldError> {
        let expected = CDR_HEADER.len() + self.size;
        if record.len() != expected {
            return Err(FieldError::BadLength { schema: self.schema.clone(), got: record.len(), expected });
        }
        if record[..CDR_HEADER.len()] != CDR_HEADER {
            let found: Vec<String> = record[..CDR_HEADER.len()].iter().map(|b| format!("{b:02x}")).collect();
            return Err(FieldError::BadHeader { schema: self.schema.clone(), found: found.join(" ") });
        }
        Ok(&record[CDR_HEADER.len()..])
    }

    /// The index of column `name`, or of every element of the array `name` (`load_pos_m` →
    /// `load_pos_m[0]`, `load_pos_m[1]`). Empty when there is no such column.
    pub fn select(&self, name: &str) -> Vec<usize> {
        let name = normalize(name);
        if let Some(i) = self.columns.iter().position(|c| c.name == name) {
            return vec![i];
        }
        let prefix = format!("{name}[");
        self.columns.iter().enumerate().filter(|(_, c)| c.name.starts_with(&prefix)).map(|(i, _)| i).collect()
    }

    /// How many elements of the repeated group a message holds (its count field, clamped).
    pub fn repeated_rows(&self, body: &[u8]) -> usize {
        match &self.repeated {
            None => 0,
            Some(r) => match r.count_column.map(|i| read(&self.columns[i], body, 0)) {
                Some(Value::U64(n)) => (n as usize).min(r.len),
                _ => r.len,
            },
        }
    }
}

/// Accepts `load_pos_m.0` as `load_pos_m[0]`.
fn normalize(name: &str) -> String {
    match name.rsplit_once('.') {
        Some((head, tail)) if !tail.is_empty() && tail.bytes().all(|b| b.is_ascii_digit()) => format!("{head}[{tail}]"),
        _ => name.to_string(),
    }
}

/// The value of `column` in `body` (a message's bytes), at `base` (a repeated element's start).
pub fn read(column: &Column, body: &[u8], base: usize) -> Value {
    let at = base + column.offset;
    let Some(bytes) = body.get(at..at + column.scalar.size()) else {
        return Value::Text(String::new());
    };
    let word = || {
        let mut w = [0u8; 8];
        w.copy_from_slice(&bytes[..8]);
        w
    };
    match column.scalar {
        Scalar::U64 => Value::U64(u64::from_le_bytes(word())),
        Scalar::I64 => Value::I64(i64::from_le_bytes(word())),
        Scalar::F64 => Value::F64(f64::from_le_bytes(word())),
        Scalar::Text(_) => Value::Text(cbrc_shm_schema::get_text(bytes)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::encode;
    use cbrc_shm_schema::{put_text, Command, CommandRecord, EstimatorState, Knot, Message, Trajectory};

    #[test]
    fn every_recorded_message_has_a_layout_of_its_size() {
        for spec in crate::topics::recorded_topics() {
            let l = Layout::of(spec.schema_name).unwrap();
            assert_eq!(l.size, spec.size, "{}", spec.schema_name);
            // Columns do not overlap and stay inside the message.
            let mut spans: Vec<(usize, usize)> =
                l.columns.iter().map(|c| (c.offset, c.offset + c.scalar.size())).collect();
            if let Some(r) = &l.repeated {
                spans.push((r.offset, r.offset + r.stride * r.len));
            }
            spans.sort();
            assert!(spans.windows(2).all(|w| w[0].1 <= w[1].0), "{}", spec.schema_name);
            assert_eq!(spans.iter().map(|s| s.1 - s.0).sum::<usize>(), l.size, "{}: gaps", spec.schema_name);
        }
    }

    #[test]
    fn values_read_back_from_encoded_messages() {
        let e = EstimatorState { t_ns: 7, seq: 3, load_pos_m: [0.25, -1.5], flags: 9, ..Default::default() };
        let l = Layout::of(EstimatorState::SCHEMA_NAME).unwrap();
        let rec = encode(&e);
        let body = l.body(&rec).unwrap();
        let get = |n: &str| read(&l.columns[l.select(n)[0]], body, 0);
        assert_eq!(get("t_ns"), Value::U64(7));
        assert_eq!(get("load_pos_m[1]"), Value::F64(-1.5));
        assert_eq!(get("load_pos_m.0"), Value::F64(0.25));
        assert_eq!(get("flags"), Value::U64(9));
        assert_eq!(l.select("load_pos_m").len(), 2);
        assert!(l.select("nope").is_empty());
        assert!(l.body(&rec[..rec.len() - 1]).is_err());

        let c = CommandRecord {
            t_ns: 1,
            seq: 2,
            request: Command { kind: 6, param_name: put_text("t_min_n"), value: 1.5, ..Default::default() },
            ..Default::default()
        };
        let l = Layout::of(CommandRecord::SCHEMA_NAME).unwrap();
        let rec = encode(&c);
        let body = l.body(&rec).unwrap();
        let get = |n: &str| read(&l.columns[l.select(n)[0]], body, 0);
        assert_eq!(get("request.kind"), Value::U64(6));
        assert_eq!(get("request.param_name"), Value::Text("t_min_n".into()));
        assert_eq!(get("request.value"), Value::F64(1.5));
    }

    #[test]
    fn trajectory_knots_are_a_repeated_group_counted_by_n_knots() {
        let mut t: Box<Trajectory> = Box::default();
        t.n_knots = 3;
        for k in 0..3 {
            t.knots[k] = Knot { t_s: k as f64 * 0.1, alpha_rad: [k as f64, -(k as f64)], ..Default::default() };
        }
        let l = Layout::of(Trajectory::SCHEMA_NAME).unwrap();
        let r = l.repeated.as_ref().unwrap();
        assert_eq!(r.field, "knots");
        let rec = encode(&*t);
        let body = l.body(&rec).unwrap();
        assert_eq!(l.repeated_rows(body), 3);
        let col = r.columns.iter().find(|c| c.name == "knots.alpha_rad[1]").unwrap();
        assert_eq!(read(col, body, r.offset + 2 * r.stride), Value::F64(-2.0));
    }
}
