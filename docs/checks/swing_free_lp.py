#!/usr/bin/env python3
"""Independent check of the planner's "0.9 x ZV" band (README, Planning): not cbrc code.

The shortest rest-to-rest move of one axis that leaves no swing, under the prototype's drum
limits (speed 20 rad/s, acceleration 50 rad/s^2, jerk 500 rad/s^3), against the ZV-shaped
time-optimal move (time-optimal + half a swing period). The drum is linear here, x = c * alpha
(c = 0.01385 m/rad: the y axis' gear at mid-span, x = 0, 0.277 m/s at 20 rad/s), the pendulum
phi'' = -(g/l) phi - x''/l with l = 0.5 m. Jerk is piecewise constant on N intervals, the
dynamics are discretized exactly (matrix exponential), and each horizon is an LP feasibility
problem (SciPy's HiGHS), bisected to 2 ms: the speed and acceleration bounds at the nodes, the
end at rest at the goal with no swing. Without the swing rows the same search gives the
time-optimal move.

    pip install scipy numpy
    python3 docs/checks/swing_free_lp.py [C_M_PER_RAD] [N]      # defaults 0.01385, 300
    LENGTHS=0.45,0.50 python3 docs/checks/swing_free_lp.py 0.01385 600

Measured on 2026-12-24 (N = 300):
    length m     0.30   0.40   0.45   0.50   0.55   0.60   0.70
    ratio to ZV  0.762  0.821  0.908  0.913  0.901  0.883  0.849
(With 0.0127 m/rad, the gear at x = -0.108 m that this said until then: 0.752, 0.901, 0.913,
0.902, 0.883, 0.865, 0.831.)
"""
import os
import sys

import numpy as np
from scipy.linalg import expm
from scipy.optimize import linprog

V_MAX, A_MAX, J_MAX = 20.0, 50.0, 500.0
G, ELL = 9.80665, 0.5
OMEGA = np.sqrt(G / ELL)


def feasible(horizon_s, dist_rad, c, n, swing):
    """Is there a jerk sequence that ends at rest at dist_rad (and with no swing)?"""
    dt = horizon_s / n
    a = np.zeros((5, 5))  # state: alpha, dalpha, ddalpha, phi, dphi
    a[0, 1] = a[1, 2] = a[3, 4] = 1.0
    a[4, 3] = -OMEGA**2
    a[4, 2] = -c / ELL
    m = np.zeros((6, 6))
    m[:5, :5] = a * dt
    m[2, 5] = dt
    e = expm(m)
    ad, bd = e[:5, :5], e[:5, 5]
    s = np.zeros((5, n))  # the state at node k as a linear map of the jerk sequence
    a_ub, b_ub = [], []
    for k in range(n):
        s = ad @ s
        s[:, k] += bd
        for row, lim in ((1, V_MAX), (2, A_MAX)):
            a_ub += [s[row].copy(), -s[row].copy()]
            b_ub += [lim, lim]
    rows = [0, 1, 2, 3, 4] if swing else [0, 1, 2]
    a_eq = np.array([s[r] for r in rows])
    b_eq = np.array([dist_rad, 0.0, 0.0, 0.0, 0.0][: len(rows)])
    res = linprog(np.zeros(n), A_ub=np.array(a_ub), b_ub=np.array(b_ub), A_eq=a_eq, b_eq=b_eq,
                  bounds=[(-J_MAX, J_MAX)] * n, method="highs")
    return res.status == 0


def min_time(dist_rad, c, n, swing, lo, hi, tol=2e-3):
    if not feasible(hi, dist_rad, c, n, swing):
        raise RuntimeError(f"not feasible at the upper bracket {hi} s")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if feasible(mid, dist_rad, c, n, swing):
            hi = mid
        else:
            lo = mid
    return hi


def main():
    c = float(sys.argv[1]) if len(sys.argv) > 1 else 0.01385
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 300
    lengths = [float(v) for v in os.environ.get("LENGTHS", "0.30,0.40,0.45,0.50,0.55,0.60,0.70").split(",")]
    period = 2 * np.pi / OMEGA
    print(f"c = {c} m/rad, N = {n}, swing period {period:.3f} s")
    for length in lengths:
        d = length / c
        t_opt = min_time(d, c, n, False, 0.1, 6.0)
        zv = t_opt + period / 2
        t_sf = min_time(d, c, n, True, t_opt, zv + 0.5)
        print(f"L {length:.2f} m: time-optimal {t_opt:.3f} s, ZV {zv:.3f} s, "
              f"swing-free {t_sf:.3f} s, ratio {t_sf / zv:.3f}")


if __name__ == "__main__":
    main()
