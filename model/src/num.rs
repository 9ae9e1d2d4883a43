//! Numbers shown to people: the one format of an `f64` in an error message or a line of
//! text meant for reading (never in JSON, CSV or TOML output, which keep full precision).
//!
//! [`Num`] prints at most [`SIGNIFICANT_DIGITS`] significant digits, as short as Rust's
//! shortest round-trip form of the rounded value allows: `63.45168272056632` shows as
//! `63.45168272`, `0.1` as `0.1`, `-0.35` as `-0.35`. A magnitude of 1e9 or more, or one
//! below 1e-6 (but not zero), is shown in exponent form: `1e300`, `1e-9`, `1.5e-7`, so a
//! huge value a user typed is a few characters, not 300 digits. `NaN`, `inf` and `-inf`
//! are shown as such, and zero (either sign) as `0`.
//!
//! [`count`] writes a count with its noun, singular for one: `1 message`, `2 messages`.

use std::fmt;

/// The most significant digits [`Num`] shows.
pub const SIGNIFICANT_DIGITS: usize = 10;

/// An `f64` formatted for people (see the [module docs](self)): `format!("{}", Num(x))`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if v.is_nan() {
            return f.write_str("NaN");
        }
        if v.is_infinite() {
            return f.write_str(if v > 0.0 { "inf" } else { "-inf" });
        }
        if v == 0.0 {
            return f.write_str("0");
        }
        // Rounded to the shown digits first, so that the exponent-form threshold applies to
        // what is shown (999999999.99 shows as 1e9, not as 1000000000).
        let e = format!("{:.*e}", SIGNIFICANT_DIGITS - 1, v);
        let rounded: f64 = e.parse().unwrap_or(v);
        let a = rounded.abs();
        if (1e-6..1e9).contains(&a) {
            // Rust's shortest form of the rounded value: never more digits than it was rounded to.
            return write!(f, "{rounded}");
        }
        // Exponent form: the mantissa without trailing zeros ("1.500000000e-7" → "1.5e-7").
        match e.split_once('e') {
            Some((mantissa, exp)) => {
                let mantissa = if mantissa.contains('.') {
                    mantissa.trim_end_matches('0').trim_end_matches('.')
                } else {
                    mantissa
                };
                write!(f, "{mantissa}e{exp}")
            }
            None => f.write_str(&e),
        }
    }
}

/// `n` and the `noun` it counts, singular for one: `count(1, "message")` is `1 message`,
/// `count(3, "message")` `3 messages`, for nouns whose plural adds an `s`; any integer type.
pub fn count(n: impl fmt::Display, noun: &str) -> String {
    let n = n.to_string();
    let s = if n == "1" { "" } else { "s" };
    format!("{n} {noun}{s}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(v: f64) -> String {
        Num(v).to_string()
    }

    #[test]
    fn numbers_for_people_are_short_and_exact_enough() {
        assert_eq!(s(f64::NAN), "NaN");
        assert_eq!(s(f64::INFINITY), "inf");
        assert_eq!(s(f64::NEG_INFINITY), "-inf");
        assert_eq!(s(1e300), "1e300");
        assert_eq!(s(-1e300), "-1e300");
        assert_eq!(s(f64::MAX), "1.797693135e308");
        assert_eq!(s(63.45168272056632), "63.45168272");
        assert_eq!(s(0.1), "0.1");
        assert_eq!(s(1e-9), "1e-9");
        assert_eq!(s(1.5e-7), "1.5e-7");
        assert_eq!(s(-0.35), "-0.35");
        assert_eq!(s(0.0), "0");
        assert_eq!(s(-0.0), "0");
        assert_eq!(s(5.0), "5");
        assert_eq!(s(40.5), "40.5");
        assert_eq!(s(1e-6), "0.000001");
        assert_eq!(s(1e9), "1e9");
        assert_eq!(s(2e9), "2e9");
        assert_eq!(s(999_999_999.0), "999999999");
        assert_eq!(s(999_999_999.99), "1e9");
        assert_eq!(s(0.1 + 0.2), "0.3");
        assert_eq!(s(5e-324), "4.940656458e-324");
    }

    #[test]
    fn one_is_singular() {
        assert_eq!(count(1usize, "message"), "1 message");
        assert_eq!(count(0u64, "message"), "0 messages");
        assert_eq!(count(2i32, "cycle"), "2 cycles");
    }
}
