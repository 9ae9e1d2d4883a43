//! Fast module geometry for the filter's update path: tables built once, looked up without
//! allocation or iteration.
//!
//! - [`KinTable`]: the forward kinematics `x(α)` of one HMCM with `dx/dα` and `d²x/dα²`
//!   (quintic Hermite spline through the exact values and derivatives of
//!   [`Hmcm::forward_kinematics`]), plus the static cable stretch's shift of the load
//!   `(δx, δz)(α)` per newton of carried weight (from [`cbrc_model::elastic::stretched_position`]).
//! - [`GeoTable`]: at a fixed depth below the pulleys, the two cables' unit vectors and tangent
//!   points as functions of the load's in-plane `x`, linear between nodes, with the slope.
//!
//! The tests compare both with the exact functions of `cbrc-model`.

use cbrc_model::elastic::{stretched_position, CableElasticity};
use cbrc_model::hmcm::{ArcModel, Hmcm};
use thiserror::Error;

/// Errors of building the tables (a geometry the kinematics rejects).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum KinError {
    /// The exact kinematics failed at a node.
    #[error("module geometry table: {detail}")]
    Geometry {
        /// What failed.
        detail: String,
    },
}

/// Intervals of the kinematics spline.
const KIN_INTERVALS: usize = 1024;
/// Nodes of the stretch table.
const STRETCH_NODES: usize = 65;
/// Intervals of the cable-geometry table.
const GEO_INTERVALS: usize = 2048;

/// `x`, `dx/dα`, `d²x/dα²` at one drum angle (m, m/rad, m/rad²).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KinJet {
    /// Load position in the module frame (m), unstretched nominal geometry.
    pub x_m: f64,
    /// `dx/dα` (m/rad).
    pub d1_m_per_rad: f64,
    /// `d²x/dα²` (m/rad²).
    pub d2_m_per_rad2: f64,
}

/// Tabulated forward kinematics of one HMCM.
#[derive(Debug, Clone)]
pub struct KinTable {
    /// Lowest tabulated drum angle (rad), load nearest `P_b2`.
    pub alpha_lo_rad: f64,
    /// Highest tabulated drum angle (rad), load nearest `P_b1`.
    pub alpha_hi_rad: f64,
    inv_h: f64,
    coef: Box<[[f64; 6]]>,
    stretch_inv_h: f64,
    /// Shift of the load `(δx, δz)` by the static stretch, per newton of weight carried (m/N).
    stretch: Box<[[f64; 2]]>,
}

impl KinTable {
    /// Tabulates `hmcm` over the drum angles of `|x| ≤ x_limit_m`; the stretch shift is computed for
    /// cables of stiffness `ea_n`.
    pub fn new(hmcm: &Hmcm, x_limit_m: f64, ea_n: f64) -> Result<Self, KinError> {
        let err = |e: String| KinError::Geometry { detail: e };
        hmcm.validate().map_err(|e| err(e.to_string()))?;
        let ik = |x: f64| hmcm.inverse_kinematics(x, ArcModel::Exact).map(|j| j.v).map_err(|e| err(e.to_string()));
        let (lo, hi) = (ik(x_limit_m)?, ik(-x_limit_m)?);
        let h = (hi - lo) / KIN_INTERVALS as f64;
        let mut nodes = Vec::with_capacity(KIN_INTERVALS + 1);
        for i in 0..=KIN_INTERVALS {
            let a = if i == KIN_INTERVALS { hi } else { lo + h * i as f64 };
            nodes.push(hmcm.forward_kinematics(a, ArcModel::Exact).map_err(|e| err(e.to_string()))?);
        }
        let coef = nodes
            .windows(2)
            .map(|w| {
                let (y0, v0, a0) = (w[0].v, h * w[0].d1, h * h * w[0].d2);
                let (y1, v1, a1) = (w[1].v, h * w[1].d1, h * h * w[1].d2);
                [
                    y0,
                    v0,
                    0.5 * a0,
                    -10.0 * y0 - 6.0 * v0 - 1.5 * a0 + 0.5 * a1 - 4.0 * v1 + 10.0 * y1,
                    15.0 * y0 + 8.0 * v0 + 1.5 * a0 - a1 + 7.0 * v1 - 15.0 * y1,
                    -6.0 * y0 - 3.0 * v0 - 0.5 * a0 + 0.5 * a1 - 3.0 * v1 + 6.0 * y1,
                ]
            })
            .collect();
        // Static stretch under a reference weight of 10 N, per newton (stretch is linear in tension).
        let w_ref_n = 10.0;
        let mass_ref = w_ref_n / cbrc_model::statics::G_M_PER_S2;
        let el = CableElasticity { ea_n };
        let sh = (hi - lo) / (STRETCH_NODES - 1) as f64;
        let mut stretch = Vec::with_capacity(STRETCH_NODES);
        for i in 0..STRETCH_NODES {
            let a = lo + sh * i as f64;
            let x0 = hmcm.forward_kinematics(a, ArcModel::Exact).map_err(|e| err(e.to_string()))?.v;
            let (p, _) = stretched_position(hmcm, &el, a, mass_ref).map_err(|e| err(e.to_string()))?;
            stretch.push([(p[0] - x0) / w_ref_n, (p[1] + hmcm.d_l_m) / w_ref_n]);
        }
        Ok(Self {
            alpha_lo_rad: lo,
            alpha_hi_rad: hi,
            inv_h: 1.0 / h,
            coef,
            stretch_inv_h: 1.0 / sh,
            stretch: stretch.into_boxed_slice(),
        })
    }

    /// `x(α)` with its derivatives; `alpha_rad` is clamped into the table (callers check
    /// [`Self::contains`] where it matters). NaN gives the lowest node.
    #[inline]
    pub fn eval(&self, alpha_rad: f64) -> KinJet {
        let u = ((alpha_rad - self.alpha_lo_rad) * self.inv_h).clamp(0.0, KIN_INTERVALS as f64);
        let u = if u.is_nan() { 0.0 } else { u };
        let i = (u as usize).min(KIN_INTERVALS - 1);
        let t = u - i as f64;
        let c = &self.coef[i];
        let v = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
        let d1 = c[1] + t * (2.0 * c[2] + t * (3.0 * c[3] + t * (4.0 * c[4] + t * 5.0 * c[5])));
        let d2 = 2.0 * c[2] + t * (6.0 * c[3] + t * (12.0 * c[4] + t * 20.0 * c[5]));
        KinJet { x_m: v, d1_m_per_rad: d1 * self.inv_h, d2_m_per_rad2: d2 * self.inv_h * self.inv_h }
    }

    /// The load's shift `(δx, δz)` (m) by the static stretch of its cables carrying `weight_n`
    /// at drum angle `alpha_rad` (linear in the weight; z negative: the load sags).
    #[inline]
    pub fn stretch_shift_m(&self, alpha_rad: f64, weight_n: f64) -> [f64; 2] {
        let n = STRETCH_NODES - 1;
        let u = ((alpha_rad - self.alpha_lo_rad) * self.stretch_inv_h).clamp(0.0, n as f64);
        let u = if u.is_nan() { 0.0 } else { u };
        let i = (u as usize).min(n - 1);
        let t = u - i as f64;
        let (a, b) = (self.stretch[i], self.stretch[i + 1]);
        [weight_n * (a[0] + t * (b[0] - a[0])), weight_n * (a[1] + t * (b[1] - a[1]))]
    }

    /// Whether `alpha_rad` lies in the tabulated range.
    #[inline]
    pub fn contains(&self, alpha_rad: f64) -> bool {
        alpha_rad >= self.alpha_lo_rad && alpha_rad <= self.alpha_hi_rad
    }
}

/// Cable geometry of one module at a load position: unit vectors from the load towards the
/// tangent points `(x, z)` of cable 1 and cable 2, and the tangent points' `x` (m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CableGeometry {
    /// Unit vectors `[u1, u2]`, each `(x, z)`.
    pub unit: [[f64; 2]; 2],
    /// Tangent points' `x` in the module frame (m).
    pub tangent_x_m: [f64; 2],
}

impl CableGeometry {
    /// The tensions `(T1, T2)` (N) that supply the in-plane force `f = (f_x, f_z)` (N):
    /// `T1 u1 + T2 u2 = f`.
    #[inline]
    pub fn tensions_for(&self, f_n: [f64; 2]) -> [f64; 2] {
        let [u1, u2] = self.unit;
        let inv = 1.0 / (u1[0] * u2[1] - u1[1] * u2[0]);
        [(f_n[0] * u2[1] - f_n[1] * u2[0]) * inv, (u1[0] * f_n[1] - u1[1] * f_n[0]) * inv]
    }
}

/// Exact tangent geometry of both cables of `hmcm` at the in-plane load point `p = (x, z)`,
/// over the outer side of each pulley (the construction of [`Hmcm::cable_line`]).
pub fn cable_geometry(hmcm: &Hmcm, p: [f64; 2]) -> CableGeometry {
    let r = hmcm.pulley_radius_m;
    let mut g = CableGeometry::default();
    for (k, (cx, side)) in [(-hmcm.c_d_m, -1.0), (hmcm.c_d_m, 1.0)].into_iter().enumerate() {
        let (dx, dz) = (p[0] - cx, p[1]);
        let d2 = dx * dx + dz * dz;
        let t = (d2 - r * r).max(1e-300).sqrt();
        let nx = (dx * r - side * dz * t) / d2;
        let nz = (dz * r + side * dx * t) / d2;
        let (tx, tz) = (cx + r * nx, r * nz);
        g.unit[k] = [(tx - p[0]) / t, (tz - p[1]) / t];
        g.tangent_x_m[k] = tx;
    }
    g
}

/// Tabulated [`CableGeometry`] of one module along its load line `z = z_m`.
#[derive(Debug, Clone)]
pub struct GeoTable {
    x_lo_m: f64,
    inv_h: f64,
    /// Per node: u1x, u1z, u2x, u2z, tx1, tx2.
    nodes: Box<[[f64; 6]]>,
}

impl GeoTable {
    /// Tabulates `hmcm` for `|x| ≤ x_limit_m` at depth `z_m` (negative, below the pulleys).
    pub fn new(hmcm: &Hmcm, x_limit_m: f64, z_m: f64) -> Self {
        let h = 2.0 * x_limit_m / GEO_INTERVALS as f64;
        let nodes = (0..=GEO_INTERVALS)
            .map(|i| {
                let g = cable_geometry(hmcm, [-x_limit_m + h * i as f64, z_m]);
                [g.unit[0][0], g.unit[0][1], g.unit[1][0], g.unit[1][1], g.tangent_x_m[0], g.tangent_x_m[1]]
            })
            .collect();
        Self { x_lo_m: -x_limit_m, inv_h: 1.0 / h, nodes }
    }

    /// Geometry at `x_m` (clamped into the table) and its derivative with respect to `x` (per m).
    #[inline]
    pub fn eval(&self, x_m: f64) -> (CableGeometry, CableGeometry) {
        let u = ((x_m - self.x_lo_m) * self.inv_h).clamp(0.0, GEO_INTERVALS as f64);
        let u = if u.is_nan() { 0.0 } else { u };
        let i = (u as usize).min(GEO_INTERVALS - 1);
        let t = u - i as f64;
        let (a, b) = (&self.nodes[i], &self.nodes[i + 1]);
        let mut v = [0.0; 6];
        let mut d = [0.0; 6];
        for k in 0..6 {
            v[k] = a[k] + t * (b[k] - a[k]);
            d[k] = (b[k] - a[k]) * self.inv_h;
        }
        let pack = |w: [f64; 6]| CableGeometry { unit: [[w[0], w[1]], [w[2], w[3]]], tangent_x_m: [w[4], w[5]] };
        (pack(v), pack(d))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_model::hmcm::Cable;

    const P: Hmcm = Hmcm::PROTOTYPE;

    #[test]
    fn kinematics_table_matches_exact_forward_kinematics() {
        let t = KinTable::new(&P, 0.48, 13_000.0).unwrap();
        let (mut e0, mut e1, mut e2) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..2001 {
            let a = t.alpha_lo_rad + (t.alpha_hi_rad - t.alpha_lo_rad) * (k as f64 + 0.37) / 2001.0;
            let exact = P.forward_kinematics(a, ArcModel::Exact).unwrap();
            let tab = t.eval(a);
            e0 = e0.max((tab.x_m - exact.v).abs());
            e1 = e1.max((tab.d1_m_per_rad - exact.d1).abs());
            e2 = e2.max((tab.d2_m_per_rad2 - exact.d2).abs());
        }
        // Worst near the span ends, where the kinematics curves most: 0.03 µm.
        assert!(e0 < 1e-7 && e1 < 1e-5 && e2 < 1e-3, "{e0} {e1} {e2}");
        assert!(t.contains(30.0) && !t.contains(-1.0) && !t.contains(f64::NAN));
        // Clamped, never a panic.
        let _ = t.eval(f64::NAN);
        let _ = t.eval(1e300);
    }

    #[test]
    fn stretch_shift_matches_elastic_model() {
        let t = KinTable::new(&P, 0.48, 13_000.0).unwrap();
        for &a in &[5.0, 20.0, 33.3, 50.0] {
            let m = 0.55;
            let (p, _) = stretched_position(&P, &CableElasticity { ea_n: 13_000.0 }, a, m).unwrap();
            let x0 = P.forward_kinematics(a, ArcModel::Exact).unwrap().v;
            let s = t.stretch_shift_m(a, m * cbrc_model::statics::G_M_PER_S2);
            assert!((s[0] - (p[0] - x0)).abs() < 2e-6, "a={a}: {s:?} vs {}", p[0] - x0);
            assert!((s[1] - (p[1] + P.d_l_m)).abs() < 2e-6, "a={a}: {s:?} vs {}", p[1] + P.d_l_m);
            assert!(s[1] < 0.0);
        }
    }

    #[test]
    fn geometry_matches_cable_line_and_table() {
        let g = GeoTable::new(&P, 0.48, -0.5);
        for &x in &[-0.4, -0.1, 0.0, 0.23, 0.45] {
            let exact = cable_geometry(&P, [x, -0.5]);
            for (k, c) in [Cable::One, Cable::Two].into_iter().enumerate() {
                let l = P.cable_line(c, [x, -0.5]);
                assert!((l.unit[0] - exact.unit[k][0]).abs() < 1e-13 && (l.unit[1] - exact.unit[k][1]).abs() < 1e-13);
                assert!((l.tangent_point_m[0] - exact.tangent_x_m[k]).abs() < 1e-13);
            }
            let (v, d) = g.eval(x);
            let h = 1e-6;
            let (p, m) = (cable_geometry(&P, [x + h, -0.5]), cable_geometry(&P, [x - h, -0.5]));
            for k in 0..2 {
                for j in 0..2 {
                    assert!((v.unit[k][j] - exact.unit[k][j]).abs() < 1e-7);
                    let fd = (p.unit[k][j] - m.unit[k][j]) / (2.0 * h);
                    assert!((d.unit[k][j] - fd).abs() < 2e-3, "{} vs {fd}", d.unit[k][j]);
                }
            }
            // Force balance against the model's statics.
            let f = [0.7, 5.2];
            let t = exact.tensions_for(f);
            let (t1, t2) = cbrc_model::statics::tensions_for_force(&P, [x, -0.5], f).unwrap();
            assert!((t[0] - t1).abs() < 1e-12 && (t[1] - t2).abs() < 1e-12);
        }
    }
}
