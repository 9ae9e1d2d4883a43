//! A forward-mode dual number with a fixed-size gradient over the filter's mechanical states,
//! so that the tension model is written once and its Jacobian row comes with it (the tests
//! compare it with finite differences). Fixed-size arrays: no allocation.
//!
//! The gradient leaves out the two step-loss offsets: they enter the model only through the
//! drum's tracking law, whose Jacobian row the filter takes from its gains, so every other
//! derivative with respect to them is zero. Nine entries instead of eleven make every operation
//! cheaper (the model's evaluation is most of the filter's time).
//!
//! The gradient's length is a parameter: `Dual<0>` carries the value alone, so the same model
//! code evaluates values only (the filter's steps between two Jacobian refreshes) at the cost of
//! plain `f64` arithmetic.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// Number of states the model reads (the mechanical states and the mass; the accumulators do
/// not enter the tension model).
pub const NG: usize = 11;

/// Entries of a [`Dual`]'s gradient.
pub const NGRAD: usize = 9;

/// The state of each gradient entry, in state order: the first [`NG`] states but the step-loss
/// offsets (2 and 7, see [`crate::model::idx`]).
pub const GRAD_STATES: [usize; NGRAD] = [0, 1, 3, 4, 5, 6, 8, 9, 10];

/// The gradient entry of each of the first [`NG`] states (`None`: not differentiated).
const GRAD_SLOT: [Option<usize>; NG] =
    [Some(0), Some(1), None, Some(2), Some(3), Some(4), Some(5), None, Some(6), Some(7), Some(8)];

/// A value and its gradient with respect to the states [`GRAD_STATES`] (`K` = [`NGRAD`]), or
/// the value alone (`K` = 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dual<const K: usize = NGRAD> {
    /// The value.
    pub v: f64,
    /// The gradient: entry `k` is the derivative with respect to state `GRAD_STATES[k]`.
    pub g: [f64; K],
}

/// The derivative with respect to state `i` in a gradient `g` over [`GRAD_STATES`] (zero for a
/// state not differentiated, or when `g` is not carried).
#[inline]
pub fn grad_entry(g: &[f64], i: usize) -> f64 {
    match GRAD_SLOT.get(i) {
        Some(Some(k)) => g.get(*k).copied().unwrap_or(0.0),
        _ => 0.0,
    }
}

impl<const K: usize> Dual<K> {
    /// A constant.
    #[inline]
    pub const fn c(v: f64) -> Self {
        Self { v, g: [0.0; K] }
    }

    /// State `i` as the independent variable, with value `v` (a constant when `i` is not
    /// differentiated or the gradient is not carried).
    #[inline]
    pub fn var(v: f64, i: usize) -> Self {
        let mut g = [0.0; K];
        if let Some(Some(k)) = GRAD_SLOT.get(i) {
            if let Some(e) = g.get_mut(*k) {
                *e = 1.0;
            }
        }
        Self { v, g }
    }

    /// The derivative with respect to state `i` (zero for a state not differentiated).
    #[inline]
    pub fn d(&self, i: usize) -> f64 {
        grad_entry(&self.g, i)
    }

    /// The gradient with respect to each of the first [`NG`] states.
    pub fn state_gradient(&self) -> [f64; NG] {
        std::array::from_fn(|i| self.d(i))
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

    /// Sine and cosine (one evaluation of both).
    #[inline]
    pub fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (self.chain(s, c), self.chain(c, -s))
    }

    /// Square.
    #[inline]
    pub fn sq(self) -> Self {
        self * self
    }

    /// `a·self + b·o` in one pass.
    #[inline]
    pub fn lin(self, a: f64, o: Self, b: f64) -> Self {
        let mut g = [0.0; K];
        for i in 0..K {
            g[i] = a * self.g[i] + b * o.g[i];
        }
        Self { v: a * self.v + b * o.v, g }
    }
}

impl<const K: usize> Add for Dual<K> {
    type Output = Dual<K>;
    #[inline]
    fn add(self, o: Dual<K>) -> Dual<K> {
        let mut g = self.g;
        for i in 0..K {
            g[i] += o.g[i];
        }
        Dual { v: self.v + o.v, g }
    }
}

impl<const K: usize> Sub for Dual<K> {
    type Output = Dual<K>;
    #[inline]
    fn sub(self, o: Dual<K>) -> Dual<K> {
        let mut g = self.g;
        for i in 0..K {
            g[i] -= o.g[i];
        }
        Dual { v: self.v - o.v, g }
    }
}

impl<const K: usize> Neg for Dual<K> {
    type Output = Dual<K>;
    #[inline]
    fn neg(self) -> Dual<K> {
        self.chain(-self.v, -1.0)
    }
}

impl<const K: usize> Mul for Dual<K> {
    type Output = Dual<K>;
    #[inline]
    fn mul(self, o: Dual<K>) -> Dual<K> {
        let mut g = [0.0; K];
        for i in 0..K {
            g[i] = self.g[i] * o.v + self.v * o.g[i];
        }
        Dual { v: self.v * o.v, g }
    }
}

impl<const K: usize> Div for Dual<K> {
    type Output = Dual<K>;
    #[inline]
    fn div(self, o: Dual<K>) -> Dual<K> {
        let inv = 1.0 / o.v;
        let q = self.v * inv;
        let mut g = [0.0; K];
        for i in 0..K {
            g[i] = (self.g[i] - q * o.g[i]) * inv;
        }
        Dual { v: q, g }
    }
}

impl<const K: usize> Add<f64> for Dual<K> {
    type Output = Dual<K>;
    #[inline]
    fn add(self, o: f64) -> Dual<K> {
        Dual { v: self.v + o, g: self.g }
    }
}

impl<const K: usize> Sub<f64> for Dual<K> {
    type Output = Dual<K>;
    #[inline]
    fn sub(self, o: f64) -> Dual<K> {
        Dual { v: self.v - o, g: self.g }
    }
}

impl<const K: usize> Mul<f64> for Dual<K> {
    type Output = Dual<K>;
    #[inline]
    fn mul(self, o: f64) -> Dual<K> {
        self.chain(self.v * o, o)
    }
}

impl<const K: usize> Mul<Dual<K>> for f64 {
    type Output = Dual<K>;
    #[inline]
    fn mul(self, o: Dual<K>) -> Dual<K> {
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
        // States 0, 1 and 3 (2 is an offset, not differentiated).
        let states = [0, 1, 3];
        let d = f([Dual::var(p[0], states[0]), Dual::var(p[1], states[1]), Dual::var(p[2], states[2])]);
        for (i, &state) in states.iter().enumerate() {
            let h = 1e-6;
            let mut a = p;
            let mut b = p;
            a[i] += h;
            b[i] -= h;
            let fa = f(a.map(Dual::c)).v;
            let fb = f(b.map(Dual::c)).v;
            assert!((d.d(state) - (fa - fb) / (2.0 * h)).abs() < 1e-7, "{i}");
        }
    }

    #[test]
    fn gradient_slots_are_the_states_but_the_offsets() {
        for (k, &state) in GRAD_STATES.iter().enumerate() {
            assert_eq!(GRAD_SLOT[state], Some(k));
            assert_eq!(Dual::<NGRAD>::var(1.0, state).d(state), 1.0);
            assert_eq!(Dual::<0>::var(1.0, state).d(state), 0.0);
        }
        assert_eq!(GRAD_SLOT.iter().filter(|s| s.is_none()).count(), NG - NGRAD);
        assert_eq!(Dual::var(1.0, 2).g, [0.0; NGRAD]);
        assert_eq!(Dual::var(1.0, 7).g, [0.0; NGRAD]);
    }
}
