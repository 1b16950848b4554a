"""The closed loop of `ugv-sim` (improved I&I, eq. 31; spiral S3; fitted gains; Table 3)
written the way a control engineer would in Python, timed with a plain RK4 loop and with
scipy's solve_ivp, and compared with a dt = 1e-5 run of ugv-sim. This is the baseline of
the "against Python" numbers of docs/performance.md; it is a benchmark, not a test.

    python3 -m venv /tmp/venv && /tmp/venv/bin/pip install numpy scipy
    ugv-sim run --dt 1e-5 --sample-every 0.1 --csv /tmp/ref.csv
    /tmp/venv/bin/python crates/sim/benches/python/closed_loop.py /tmp/ref.csv [--plain]
"""

import csv
import math
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

M, J, R_WHEEL, R_HALF = 15.0, 15.0, 0.127, 0.25
A, B = 1.0 / (R_WHEEL * M), R_HALF / (R_WHEEL * J)
K1 = K2 = K3 = 10.0
K4 = K5 = 30.0
RHO1 = RHO2 = 15.0
SIG1 = SIG2 = 10.0
TAU_D = (5.0, 5.0)
Y0 = [-2.0, 0.5, -0.5, 0.0, 0.0, -1.5, 0.0, 0.4538, 10.0, 10.0]
HORIZON, SPACING = 50.0, 0.1


def rate(t, y):
    x, yy, th, v, w, xr, yr, thr, n1, n2 = y
    d = t + 10.0
    vr, dvr = 1.5 - 1.5 * t / d, -15.0 / (d * d)
    wr, dwr = (1.0 + 2.0 * t) / d, 19.0 / (d * d)
    c, s = math.cos(th), math.sin(th)
    xe = c * (xr - x) + s * (yr - yy)
    ye = -s * (xr - x) + c * (yr - yy)
    te = thr - th
    cte, ste = math.cos(te), math.sin(te)
    vd = K1 * xe + vr * cte
    wd = wr + K3 * ye * vr + K2 * ste
    dxe = w * ye - v + vr * cte
    dye = -w * xe + vr * ste
    dte = wr - w
    dvd = K1 * dxe + dvr * cte - vr * ste * dte
    dwd = dwr + K3 * (dye * vr + ye * dvr) + K2 * cte * dte
    ve, we = vd - v, wd - w
    phi1, phi2 = c / M, 1.0 / J
    est1 = n1 + SIG1 * RHO1 * v * c / M
    est2 = n2 + SIG2 * RHO2 * w / J
    tau1 = (dvd - phi1 * est1 + xe + K4 * ve) / A
    tau2 = (dwd - phi2 * est2 + ste / K3 + K5 * we) / B
    dn1 = (-SIG1 * (-RHO1 * v * s / M) * w
           - SIG1 * (RHO1 * c / M) * (A * tau1 + phi1 * est1) - ve * phi1)
    dn2 = -SIG2 * (RHO2 / J) * (B * tau2 + phi2 * est2) - we * phi2
    return [v * c, v * s, w, A * tau1 + phi1 * TAU_D[0], B * tau2 + phi2 * TAU_D[1],
            vr * math.cos(thr), vr * math.sin(thr), wr, dn1, dn2]


def observed(y):
    """The CSV's state columns: x y theta v omega xr yr thetar est1 est2."""
    x, yy, th, v, w, xr, yr, thr, n1, n2 = y
    return [x, yy, th, v, w, xr, yr, thr,
            n1 + SIG1 * RHO1 * v * math.cos(th) / M, n2 + SIG2 * RHO2 * w / J]


def plain_rk4(dt):
    y, out, every = list(Y0), [], round(SPACING / dt)
    for i in range(round(HORIZON / dt) + 1):
        t = i * dt
        if i % every == 0:
            out.append(observed(y))
        k1 = rate(t, y)
        k2 = rate(t + dt / 2, [a + dt / 2 * b for a, b in zip(y, k1)])
        k3 = rate(t + dt / 2, [a + dt / 2 * b for a, b in zip(y, k2)])
        k4 = rate(t + dt, [a + dt * b for a, b in zip(y, k3)])
        y = [a + dt / 6 * (p + 2 * q + 2 * r + s) for a, p, q, r, s in zip(y, k1, k2, k3, k4)]
    return out


def scipy_run(method, tol):
    t_eval = np.arange(0.0, HORIZON + 1e-9, SPACING)
    sol = solve_ivp(rate, (0.0, HORIZON), Y0, method=method, t_eval=t_eval,
                    rtol=tol, atol=tol)
    return [observed(sol.y[:, i]) for i in range(sol.y.shape[1])]


def reference(path):
    cols = ["x", "y", "theta", "v", "omega", "xr", "yr", "thetar", "est1", "est2"]
    with open(path) as f:
        return [[float(row[c]) for c in cols] for row in csv.DictReader(f)]


def timed(f, repeats):
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = f()
        best = min(best, time.perf_counter() - start)
    return result, best


def main():
    ref = reference(sys.argv[1])
    runs = [("solve_ivp RK45 rtol=atol=1e-9", lambda: scipy_run("RK45", 1e-9), 3),
            ("solve_ivp LSODA rtol=atol=1e-10", lambda: scipy_run("LSODA", 1e-10), 3),
            ("solve_ivp LSODA rtol=atol=1e-11", lambda: scipy_run("LSODA", 1e-11), 3),
            ("solve_ivp LSODA rtol=atol=1e-12", lambda: scipy_run("LSODA", 1e-12), 3),
            ("solve_ivp DOP853 rtol=atol=1e-10", lambda: scipy_run("DOP853", 1e-10), 3)]
    if "--plain" in sys.argv:
        runs.insert(0, ("plain Python RK4 dt=1e-4", lambda: plain_rk4(1e-4), 1))
    for name, f, repeats in runs:
        out, secs = timed(f, repeats)
        dev = max(abs(a - b) for p, q in zip(out, ref) for a, b in zip(p, q))
        print(f"{name:<36} {secs * 1e3:10.1f} ms   max |dev| {dev:.2e}")


if __name__ == "__main__":
    main()
