"""Reference values for models/hhv.hyb and models/tests/hhv_short.hyb.

Accumulator operating window (Table 6.3.1.1: HPA 13..44 MPa, LPA 0.5..0.95 MPa, 69 L shells,
Table 6.2.1.1: HPA 5.5 kg N2, LPA 0.3 kg, 5 kg foam each) as oil volume ratios r (eq. 6.2.1.18)
at 293.15 K, from the BWR equation of library/Hydraulic/Nitrogen.hyb (refit constants) and from
CoolProp 8.0.0 (Span et al. reference equation) for comparison. Run: python3 models/hhv_reference.py
"""
import math
from scipy.optimize import brentq

R = 296.8038958
A0, B0, C0 = 135.44926, 1.4514557e-3, 1.1833684e6
a, b, c, alpha, gamma = 0.0893508, 2.7980957e-6, 3701.6275, 9.4076585e-9, 1.1062141e-5
cv0 = (738.3216385, 0.0657296155, -3.491518408e-4, 6.030368744e-7)


def p_bwr(T, v):
    g = gamma / v**2
    return (R * T / v + (B0 * R * T - A0 - C0 / T**2) / v**2 + (b * R * T - a) / v**3
            + a * alpha / v**6 + c * (1 + g) * math.exp(-g) / (v**3 * T**2))


def u_bwr(T, v):
    """Specific internal energy from the BWR equation, relative to the ideal gas at 0 K
    (u = int c_v0 dT + int_inf^v (T dp/dT - p) dv)."""
    Y = gamma / v**2
    u0 = cv0[0] * T + cv0[1] * T**2 / 2 + cv0[2] * T**3 / 3 + cv0[3] * T**4 / 4
    return (u0 - (A0 + 3 * C0 / T**2) / v - a / (2 * v**2) + a * alpha / (5 * v**5)
            + 3 * c / (2 * gamma * T**2) * (2 - (2 + Y) * math.exp(-Y)))


def v_of_p(T, p):
    return brentq(lambda v: p_bwr(T, v) - p, 1.2e-3, 10.0)


T0 = 293.15
V_max, V_foam = 0.069, 5.0 / 1200
rho_oil = 870.0
if __name__ == "__main__":
    try:
        import CoolProp.CoolProp as CP
    except ImportError:
        CP = None
    for name, m, plo, phi in (("HPA", 5.5, 13e6, 44e6), ("LPA", 0.3, 0.5e6, 0.95e6)):
        for p in (plo, phi):
            v = v_of_p(T0, p)
            Vg = m * v
            r = (V_max - Vg - V_foam) / V_max
            ref = ""
            if CP:
                vcp = 1 / CP.PropsSI("D", "T", T0, "P", p, "Nitrogen")
                ref = f"  CoolProp V_gas {m * vcp * 1e3:.3f} L"
            print(f"{name} p {p / 1e6:6.2f} MPa: V_gas {Vg * 1e3:.3f} L, r {r:.5f}{ref}")
    # Isothermal stored work 13 -> 44 MPa (293.15 K), int p dV, and the adiabatic one.
    m = 5.5
    v1, v2 = v_of_p(T0, 13e6), v_of_p(T0, 44e6)
    n = 4000
    W = 0.0
    for i in range(n):
        va = v1 + (v2 - v1) * i / n
        vb = v1 + (v2 - v1) * (i + 1) / n
        W -= 0.5 * (p_bwr(T0, va) + p_bwr(T0, vb)) * (vb - va) * m
    print(f"HPA isothermal work 13 -> 44 MPa at 293.15 K: {W / 1e3:.1f} kJ (Table 6.3.1.1: 625 kJ)")
