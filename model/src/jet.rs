//! Second-order forward-mode automatic differentiation.
//!
//! A [`Jet`] carries a value and its first and second derivatives with respect
//! to one scalar parameter. Evaluating a formula on jets gives the formula's
//! exact derivatives (up to rounding), which is how this crate gets `dx/dα`,
//! `d²x/dα²`, `g'(α)` and `g''(α)` from one implementation of each formula
//! instead of hand-derived (and hand-misprinted) derivative expressions.
//! Every use is cross-checked against finite differences in the tests.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// A value with its first and second derivatives with respect to one parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jet {
    /// The value.
    pub v: f64,
    /// First derivative.
    pub d1: f64,
    /// Second derivative.
    pub d2: f64,
}

impl Jet {
    /// A constant (both derivatives zero).
    pub const fn constant(v: f64) -> Self {
        Self { v, d1: 0.0, d2: 0.0 }
    }

    /// The independent variable itself (first derivative one).
    pub const fn variable(v: f64) -> Self {
        Self { v, d1: 1.0, d2: 0.0 }
    }

    /// Applies a scalar function given its value and first two derivatives at `self.v`.
    fn chain(self, f: f64, df: f64, ddf: f64) -> Self {
        Self { v: f, d1: df * self.d1, d2: ddf * self.d1 * self.d1 + df * self.d2 }
    }

    /// Square root.
    pub fn sqrt(self) -> Self {
        let s = self.v.sqrt();
        self.chain(s, 0.5 / s, -0.25 / (s * self.v))
    }

    /// Square.
    pub fn sq(self) -> Self {
        self * self
    }

    /// Arc tangent.
    pub fn atan(self) -> Self {
        let q = 1.0 + self.v * self.v;
        self.chain(self.v.atan(), 1.0 / q, -2.0 * self.v / (q * q))
    }

    /// Arc sine (argument in (-1, 1)).
    pub fn asin(self) -> Self {
        let q = 1.0 - self.v * self.v;
        let sq = q.sqrt();
        self.chain(self.v.asin(), 1.0 / sq, self.v / (q * sq))
    }

    /// Arc cosine (argument in (-1, 1)).
    pub fn acos(self) -> Self {
        let a = self.asin();
        Self { v: self.v.acos(), d1: -a.d1, d2: -a.d2 }
    }

    /// Sine.
    pub fn sin(self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(s, c, -s)
    }

    /// Cosine.
    pub fn cos(self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(c, -s, -c)
    }

    /// Composes with an inner function: `self` is `f(u)` differentiated with
    /// respect to `u`, `inner` is `u(t)`; the result is `f(u(t))` with respect to `t`.
    pub fn compose(self, inner: Jet) -> Self {
        Self { v: self.v, d1: self.d1 * inner.d1, d2: self.d2 * inner.d1 * inner.d1 + self.d1 * inner.d2 }
    }

    /// The derivatives of the inverse function: if `self` is `y = f(t)` with
    /// its derivatives, the result is `t = f⁻¹(y)` with derivatives in `y`
    /// (value `t` supplied by the caller).
    pub fn inverse(self, t: f64) -> Self {
        let d1 = 1.0 / self.d1;
        Self { v: t, d1, d2: -self.d2 * d1 * d1 * d1 }
    }
}

impl From<f64> for Jet {
    fn from(v: f64) -> Self {
        Jet::constant(v)
    }
}

impl Add for Jet {
    type Output = Jet;
    fn add(self, o: Jet) -> Jet {
        Jet { v: self.v + o.v, d1: self.d1 + o.d1, d2: self.d2 + o.d2 }
    }
}

impl Sub for Jet {
    type Output = Jet;
    fn sub(self, o: Jet) -> Jet {
        Jet { v: self.v - o.v, d1: self.d1 - o.d1, d2: self.d2 - o.d2 }
    }
}

impl Neg for Jet {
    type Output = Jet;
    fn neg(self) -> Jet {
        Jet { v: -self.v, d1: -self.d1, d2: -self.d2 }
    }
}

impl Mul for Jet {
    type Output = Jet;
    fn mul(self, o: Jet) -> Jet {
        Jet {
            v: self.v * o.v,
            d1: self.d1 * o.v + self.v * o.d1,
            d2: self.d2 * o.v + 2.0 * self.d1 * o.d1 + self.v * o.d2,
        }
    }
}

impl Div for Jet {
    type Output = Jet;
    fn div(self, o: Jet) -> Jet {
        let inv = 1.0 / o.v;
        let q = self.v * inv;
        let d1 = (self.d1 - q * o.d1) * inv;
        let d2 = (self.d2 - 2.0 * d1 * o.d1 - q * o.d2) * inv;
        Jet { v: q, d1, d2 }
    }
}

macro_rules! scalar_ops {
    ($($tr:ident $f:ident),*) => {$(
        impl $tr<f64> for Jet {
            type Output = Jet;
            fn $f(self, o: f64) -> Jet { $tr::$f(self, Jet::constant(o)) }
        }
        impl $tr<Jet> for f64 {
            type Output = Jet;
            fn $f(self, o: Jet) -> Jet { $tr::$f(Jet::constant(self), o) }
        }
    )*};
}
scalar_ops!(Add add, Sub sub, Mul mul, Div div);

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of value and first derivative, step `h`.
    fn fd(f: impl Fn(f64) -> f64, t: f64, h: f64) -> (f64, f64) {
        let d1 = (f(t + h) - f(t - h)) / (2.0 * h);
        let d2 = (f(t + h) - 2.0 * f(t) + f(t - h)) / (h * h);
        (d1, d2)
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let f = |t: Jet| {
            ((t.sq() + 0.3).sqrt() / (t + 2.0)).atan() + (t * 0.4).asin() - (t * 0.3).acos() * t.sin() + t.cos()
        };
        let fv = |t: f64| f(Jet::constant(t)).v;
        for &t in &[-0.9, -0.2, 0.1, 0.7, 1.3] {
            let j = f(Jet::variable(t));
            let (d1, d2) = fd(fv, t, 1e-4);
            assert!((j.d1 - d1).abs() < 1e-7, "d1 at {t}: {} vs {}", j.d1, d1);
            assert!((j.d2 - d2).abs() < 1e-5, "d2 at {t}: {} vs {}", j.d2, d2);
        }
    }

    #[test]
    fn inverse_function_derivatives() {
        // y = t^3 + t, t = f^-1(y)
        let t = 0.8;
        let y = Jet::variable(t) * Jet::variable(t) * Jet::variable(t) + Jet::variable(t);
        let inv = y.inverse(t);
        let solve = |y: f64| {
            let mut t = 0.5;
            for _ in 0..60 {
                t -= (t * t * t + t - y) / (3.0 * t * t + 1.0);
            }
            t
        };
        let (d1, d2) = fd(solve, y.v, 1e-4);
        assert!((inv.d1 - d1).abs() < 1e-8);
        assert!((inv.d2 - d2).abs() < 1e-5);
    }
}
