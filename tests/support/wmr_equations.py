"""The plant's equations (9)-(11) written for the tests from the design (docs/design.md),
independently of the C code (fmus/wmr) and of components/robot_model.py, to check both."""

from __future__ import annotations

import math

__all__ = ["rhs"]


def rhs(p: dict, u_r: float, u_l: float, tau_v: float, tau_w: float):
    """Right-hand side of eqs. (9)-(11), written from the design (docs/design.md)
    independently of the C code and of components/robot_model.py. State: x, y, theta, v,
    omega, i_r, i_l."""
    m = p["m_c"] + 2 * p["m_w"]
    inertia = p["I_c"] + 2 * p["I_m"] + p["m_c"] * p["d"] ** 2 + 2 * p["m_w"] * p["b"] ** 2
    r, b = p["r"], p["b"]

    def f(_t, s):
        _, _, th, v, w, i_r, i_l = s
        wr, wl = (v + b * w) / r, (v - b * w) / r
        if p["L_a"] > 0:
            tr, tl = p["K1"] * p["R_a"] * i_r, p["K1"] * p["R_a"] * i_l
            di_r = (u_r - p["R_a"] * i_r - p["K2"] / p["K1"] * wr) / p["L_a"]
            di_l = (u_l - p["R_a"] * i_l - p["K2"] / p["K1"] * wl) / p["L_a"]
        else:
            tr, tl = p["K1"] * u_r - p["K2"] * wr, p["K1"] * u_l - p["K2"] * wl
            di_r = di_l = 0.0
        fv = p["F_v_lin"] * v + p["F_c_lin"] * math.tanh(v / p["eps_sgn"])
        fw = p["F_v_ang"] * w + p["F_c_ang"] * math.tanh(w / p["eps_sgn"])
        dv = ((tr + tl) / r - p["m_c"] * p["d"] * w**2 - fv - tau_v) / m
        dw = (b * (tr - tl) / r + p["m_c"] * p["d"] * w * v - fw - tau_w) / inertia
        return [v * math.cos(th), v * math.sin(th), w, dv, dw, di_r, di_l]

    return f
