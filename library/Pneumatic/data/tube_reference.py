"""Closed-form reference values of library/Pneumatic/Tests/TubeLosses.hyb.

Steady flow of air at 293 K through the 1.5 m x 50 mm line of Table 7.2.4.1.2 into a tank at a
fixed state, with the ambient at 293 K (so no heat is lost): Darcy-Weisbach with the laminar
(64/Re, Hagen-Poiseuille) and Blasius friction factors and the entry loss xi = 1 (design document
eqs. 7.2.4.1.9, 7.2.4.1.22-24), and the exit loss xi = 0.5 (1 - (D/D_tank)^2) for reverse flow.
Viscosity by Sutherland's law (Fluid.Gas.airViscosity). python3 with scipy.
"""
import math
from scipy.optimize import brentq

R = 287.05; T = 293.0; L = 1.5; D = 0.05; A = math.pi / 4 * D * D
mu = 1.716e-5 * (T / 273.15) ** 1.5 * (273.15 + 110.4) / (T + 110.4)

def dp_of(m, p_tube, p_tank, xi):
    rho = (p_tube / (R * T) + p_tank / (R * T)) / 2
    Re = abs(m) * D / (A * mu)
    lam = 64 / Re if Re < 2300 else 0.316 * Re ** -0.25
    assert Re < 2300 or Re > 4000, Re
    return (lam * L / D + xi) * m * abs(m) / (2 * rho * A * A), Re

def solve(m, p_tank, xi):
    p = brentq(lambda p: p - p_tank - dp_of(m, p, p_tank, xi)[0], p_tank * 0.5, p_tank * 1.5, xtol=1e-12)
    return p - p_tank, dp_of(m, p, p_tank, xi)[1]

if __name__ == "__main__":
    print("mu", mu)
    print("laminar 2e-4 kg/s into 1 bar:", solve(2e-4, 1e5, 1.0))
    print("turbulent 0.05 kg/s into 2 bar:", solve(0.05, 2e5, 1.0))
    print("turbulent -0.05 kg/s out of 2 bar:", solve(-0.05, 2e5, 0.5 * (1 - (0.05 / 0.24) ** 2)))


def heat_loss_steady(mdot=0.01, T_in=400.0, T_amb=293.0, h2=8.0, a=0.01, lam_w=0.8, eps=0.1):
    """Steady air temperature in the line with hot air flowing through it (eqs. 7.2.4.1.25-28):
    mdot c_p (T_in - T) = h_tube S (T - T_amb) + sigma eps S (T_w^4 - T_amb^4)."""
    cp = 3.5 * R; sigma = 5.670374419e-8; S = math.pi * D * L
    def props(T):
        mu_T = 1.716e-5 * (T / 273.15) ** 1.5 * (273.15 + 110.4) / (T + 110.4)
        k_T = 0.0241 * (T / 273.15) ** 1.5 * (273.15 + 194) / (T + 194)
        Re = math.sqrt(mdot**2 + 1e-12) * D / (A * mu_T)
        Pr = cp * mu_T / k_T
        f = (0.79 * math.log(max(Re, 3000)) - 1.64) ** -2
        Rg = max(Re, 3000)
        gn = (f / 8) * (Rg - 1000) * Pr / (1 + 12.7 * math.sqrt(f / 8) * (Pr ** (2 / 3) - 1))
        Nu = max(3.66, gn * min(1, Re / 3000))
        return k_T * Nu / D, Re
    def balance(T):
        h1, _ = props(T)
        ht = 1 / (1 / h1 + a / lam_w + 1 / h2)
        Tw = (h1 * T + h2 * T_amb) / (h1 + h2)
        return mdot * cp * (T_in - T) - ht * S * (T - T_amb) - sigma * eps * S * (Tw**4 - T_amb**4)
    T = brentq(balance, T_amb, T_in, xtol=1e-12)
    h1, Re = props(T)
    ht = 1 / (1 / h1 + a / lam_w + 1 / h2)
    Tw = (h1 * T + h2 * T_amb) / (h1 + h2)
    return dict(T=T, h_1=h1, h_tube=ht, T_wall=Tw, Re=Re, Q_conv=ht * S * (T - T_amb),
                Q_rad=sigma * eps * S * (Tw**4 - T_amb**4))


if __name__ == "__main__":
    print("hot air 0.01 kg/s at 400 K through the line, ambient 293 K:", heat_loss_steady())


def quasi_static(mdot, p_tank, T_tank, T_in=None, T_amb=293.0, h2=8.0, a=0.01, lam_w=0.8, eps=0.1):
    """QuasiStaticLine: losses with the tank-side density and viscosity, stream outlet temperature
    T_amb + (T_in - T_amb) exp(-U S / (|m| c_p)) (constant-U tube), U by eq. 7.2.4.1.26 with the
    radiation linearized at the ambient (4 sigma eps T_amb^3 added to h_2)."""
    cp = 3.5 * R; sigma = 5.670374419e-8; S = math.pi * D * L
    mu_T = 1.716e-5 * (T_tank / 273.15) ** 1.5 * (273.15 + 110.4) / (T_tank + 110.4)
    k_T = 0.0241 * (T_tank / 273.15) ** 1.5 * (273.15 + 194) / (T_tank + 194)
    rho = p_tank / (R * T_tank)
    Re = math.sqrt(mdot**2 + 1e-12) * D / (A * mu_T)
    lam = 0.316 * Re ** -0.25 if Re > 4000 else 64 / Re
    xi = 1.0 if mdot > 0 else 0.5 * (1 - (D / 0.24) ** 2)
    dp = (lam * L / D + xi) * mdot * abs(mdot) / (2 * rho * A * A)
    Pr = cp * mu_T / k_T
    Rg = max(Re, 3000); f = (0.79 * math.log(Rg) - 1.64) ** -2
    gn = (f / 8) * (Rg - 1000) * Pr / (1 + 12.7 * math.sqrt(f / 8) * (Pr ** (2 / 3) - 1))
    h1 = k_T * max(3.66, gn * min(1, Re / 3000)) / D
    U = 1 / (1 / h1 + a / lam_w + 1 / (h2 + 4 * sigma * eps * T_amb**3))
    e = math.exp(-U * S / (cp * math.sqrt(mdot**2 + 1e-12)))
    out = dict(dp=dp, Re=Re, h_1=h1, U=U, e=e)
    if mdot > 0:
        T_out = T_amb + (T_in - T_amb) * e
        out.update(T_out=T_out, H_tank=mdot * cp * T_out, Q_loss=mdot * cp * (T_in - T_out))
    else:
        T_a = T_amb + (T_tank - T_amb) * e
        out.update(T_a=T_a, Q_loss=-mdot * cp * (T_tank - T_a))
    return out


if __name__ == "__main__":
    print("quasi-static, 0.01 kg/s of 400 K air into 2 bar, 293 K:", quasi_static(0.01, 2e5, 293.0, T_in=400.0))
    print("quasi-static, 0.05 kg/s out of 2 bar, 500 K:", quasi_static(-0.05, 2e5, 500.0))


def lumped_steady(mdot, p_tank, T_in, T_amb=293.0):
    """LumpedLine at steady flow: the held air's temperature from the balance of eqs.
    7.2.4.1.25-28 (heat_loss_steady: the same equations as Tube's), the losses of eqs.
    7.2.4.1.9-10, 7.2.4.1.22-24 with the density and viscosity of that air at the tank-side
    pressure. mdot > 0: T_in is the supply's; mdot < 0: the tank's."""
    out = heat_loss_steady(mdot=abs(mdot), T_in=T_in, T_amb=T_amb)
    T = out["T"]
    mu_T = 1.716e-5 * (T / 273.15) ** 1.5 * (273.15 + 110.4) / (T + 110.4)
    rho = p_tank / (R * T)
    m_abs = math.sqrt(mdot**2 + 1e-12)
    Re = m_abs * D / (A * mu_T)
    assert Re > 4000
    lam = 0.316 * Re ** -0.25
    xi = 1.0 if mdot > 0 else 0.5 * (1 - (D / 0.24) ** 2)
    out.update(dp=(lam * L / D + xi) * mdot * abs(mdot) / (2 * rho * A * A), m_air=rho * A * L,
               H_b=mdot * 3.5 * R * (T if mdot > 0 else T_in))
    return out


if __name__ == "__main__":
    print("lumped, 0.01 kg/s of 400 K air into 2 bar:", lumped_steady(0.01, 2e5, 400.0))
    print("lumped, 0.05 kg/s out of 2 bar, 500 K:", lumped_steady(-0.05, 2e5, 500.0))


def motor_through_lumped_line(x=-0.1, w=193.9, p_tank=13.0791e5, T_tank=411.67, D_2=2e-3 - 2e-3 / 1.2):
    """Tests/LumpedLineSwitch.hyb: the PMC in motor mode at displacement x draws from a tank at a
    fixed state through LumpedLine; at steady state its intake is the line's air, so the flow
    m = D_2 x p_a / (R T) w / (2 pi) (eqs. 7.2.2.9-11, p_a = p_tank + dp) and the line's
    temperature T (lumped_steady at |m|) are solved together by fixed-point iteration."""
    T, dp = T_tank, 0.0
    for _ in range(200):
        m = D_2 * x * (p_tank + dp) / (R * T) * w / (2 * math.pi)
        out = lumped_steady(m, p_tank, T_tank)
        converged = abs(out["T"] - T) < 1e-11 and abs(out["dp"] - dp) < 1e-11
        T, dp = out["T"], out["dp"]
        if converged:
            break
    out.update(m_flow=m)
    return out


if __name__ == "__main__":
    print("PMC motor at x = -0.1 through the lumped line, 13.08 bar, 411.67 K:", motor_through_lumped_line())
