//! A forward-mode dual number with a fixed-size gradient over the filter's mechanical states,
//! so that the tension model is written once and its Jacobian row comes with it (the tests
//! compare it with finite differences). Fixed-size arrays: no allocation.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// Number of states a [`Dual`] differentiates with respect to (the mechanical states and the
/// mass; the accumulators do not enter the tension model).
pub const NG: usize = 11;

/// A value and its gradient with respect to the first [`NG`] filter states.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual {
    /// The value.
    pub v: f64,
    /// The gradient.
    pub g: [f64; NG],
}

impl Dual {
    /// A constant.
    #[inline]
    pub const fn c(v: f64) -> Self {
        Self { v, g: [0.0; NG] }
    }

    /// The independent variable number `i` with value `v`.
    #[inline]
    pub fn var(v: f64, i: usize) -> Self {
        let mut g = [0.0; NG];
        if i < NG {
            g[i] = 1.0;
        }
        Self { v, g }
    }

    /// `f(self)` given `f` and `f'` at `self.v`.
    #[inline]
    pub fn chain(self, f: f64, df: f64) -> Self {
        let mut g = self.g;
        for x in &mut g {
            *x *= df;
        }
        Self { v: f, g }
    }

    /// Sine.
    #[inline]
    pub fn sin(self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(s, c)
    }

    /// Cosine.
    #[inline]
    pub fn cos(self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(c, -s)
    }

    /// Square.
    #[inline]
    pub fn sq(self) -> Self {
        self * self
    }

    /// `a·self + b·o` in one pass.
    #[inline]
    pub fn lin(self, a: f64, o: Dual, b: f64) -> Self {
        let mut g = [0.0; NG];
        for i in 0..NG {
            g[i] = a * self.g[i] + b * o.g[i];
        }
        Self { v: a * self.v + b * o.v, g }
    }
}

impl Add for Dual {
    type Output = Dual;
    #[inline]
    fn add(self, o: Dual) -> Dual {
        let mut g = self.g;
        for i in 0..NG {
            g[i] += o.g[i];
        }
        Dual { v: self.v + o.v, g }
    }
}

impl Sub for Dual {
    type Output = Dual;
    #[inline]
    fn sub(self, o: Dual) -> Dual {
        let mut g = self.g;
        for i in 0..NG {
            g[i] -= o.g[i];
        }
        Dual { v: self.v - o.v, g }
    }
}

impl Neg for Dual {
    type Output = Dual;
    #[inline]
    fn neg(self) -> Dual {
        self.chain(-self.v, -1.0)
    }
}

impl Mul for Dual {
    type Output = Dual;
    #[inline]
    fn mul(self, o: Dual) -> Dual {
        let mut g = [0.0; NG];
        for i in 0..NG {
            g[i] = self.g[i] * o.v + self.v * o.g[i];
        }
        Dual { v: self.v * o.v, g }
    }
}

impl Div for Dual {
    type Output = Dual;
    #[inline]
    fn div(self, o: Dual) -> Dual {
        let inv = 1.0 / o.v;
        let q = self.v * inv;
        let mut g = [0.0; NG];
        for i in 0..NG {
            g[i] = (self.g[i] - q * o.g[i]) * inv;
        }
        Dual { v: q, g }
    }
}

impl Add<f64> for Dual {
    type Output = Dual;
    #[inline]
    fn add(self, o: f64) -> Dual {
        Dual { v: self.v + o, g: self.g }
    }
}

impl Sub<f64> for Dual {
    type Output = Dual;
    #[inline]
    fn sub(self, o: f64) -> Dual {
        Dual { v: self.v - o, g: self.g }
    }
}

impl Mul<f64> for Dual {
    type Output = Dual;
    #[inline]
    fn mul(self, o: f64) -> Dual {
        self.chain(self.v * o, o)
    }
}

impl Mul<Dual> for f64 {
    type Output = Dual;
    #[inline]
    fn mul(self, o: Dual) -> Dual {
        o.chain(o.v * self, self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradient_matches_finite_differences() {
        let f =
            |x: [Dual; 3]| (x[0] * x[1] + x[2].sin() * 2.0 - x[1] / (x[0] + 3.0)).sq() + x[2].cos() * x[0] - (-x[1]);
        let p = [0.3, -1.2, 0.7];
        let d = f([Dual::var(p[0], 0), Dual::var(p[1], 1), Dual::var(p[2], 2)]);
        for i in 0..3 {
            let h = 1e-6;
            let mut a = p;
            let mut b = p;
            a[i] += h;
            b[i] -= h;
            let fa = f(a.map(Dual::c)).v;
            let fb = f(b.map(Dual::c)).v;
            assert!((d.g[i] - (fa - fb) / (2.0 * h)).abs() < 1e-7, "{i}");
        }
    }
}
