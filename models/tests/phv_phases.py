#!/usr/bin/env python3
"""Phase figures of the PHV runs (models/phv*.hyb) from `hybc simulate ... --interval 1` CSVs.

Usage: phv_phases.py RUN.csv [RUN.csv ...]
Prints, per run, for each phase (NEDC: ECE 0-780 s, EUDC 780-1180 s; FTP-75: whole run) the
fuel economy (l/100 km), the tank's mean air temperature (K, Table 7.3.4.1 "mean AST
temperature"), the mean air-to-wall heat flow (kW) and its integral (kJ, Table 7.3.4.1 "AST heat
loss"), from differences of the cumulative report variables (fuel_volume_l, distance,
T_tank_int, E_heat_loss), and the end values of SOC, E_stored, the corrected fuel economy and
the shaft closure.

With several NEDC runs at different soc_start (`--set soc_start=...`) it also fits the UN ECE
R101 (Annex 8) style regression of the fuel consumption on the stored-energy change E_stored
(tank exergy, eq. 7.2.4.3.2) and prints the fuel economy at E_stored = 0 and the slope as an
equivalence factor s = LHV dm_fuel / dE_stored.
"""
import csv
import sys

LHV = 43.2e6
RHO = 745.0


def load(path):
    rows = list(csv.DictReader(open(path)))
    return rows


def at(rows, t, name):
    best = min(rows, key=lambda r: abs(float(r['time']) - t))
    return float(best[name])


def phase(rows, t0, t1):
    d = lambda n: at(rows, t1, n) - at(rows, t0, n)
    dist = d('distance')
    fe = d('fuel_volume_l') / (dist / 1e5) if dist > 0 else float('nan')
    dt = t1 - t0
    return dict(fe=fe, T=d('T_tank_int') / dt, Q=d('E_heat_loss') / dt / 1e3, E=d('E_heat_loss') / 1e3)


def main(paths):
    reg = []
    for p in paths:
        rows = load(p)
        t_end = float(rows[-1]['time'])
        print(p, 't_end = %.0f s' % t_end)
        phases = [('ECE', 0, 780), ('EUDC', 780, 1180), ('NEDC', 0, 1180)] if abs(t_end - 1180) < 1 else [('all', 0, t_end)]
        for name, t0, t1 in phases:
            ph = phase(rows, t0, t1)
            print('  %-5s FE %.3f l/100km  T_mean %.0f K  Q_mean %.2f kW  heat loss %.1f kJ' % (name, ph['fe'], ph['T'], ph['Q'], ph['E']))
        last = rows[-1]
        traction = float(last['E_direct_traction']) + float(last['E_hybrid_traction'])
        print('  end: soc %.4f  E_stored %.1f kJ  FE %.4f  FE_corr %.4f  eta_hyb %.3f  eta_eng %.3f  closure %.1f J (%.3f %% of traction)'
              % (float(last['soc']), float(last['E_stored']) / 1e3, float(last['fuel_economy']),
                 float(last['fuel_economy_corrected']), float(last['eta_hybrid_mean']),
                 float(last['eta_engine_mean']), float(last['E_closure']), 100 * float(last['E_closure']) / traction))
        if abs(t_end - 1180) < 1:
            m_fuel = float(last['fuel_volume_l']) * 1e-3 * RHO
            reg.append((float(last['E_stored']), m_fuel, float(last['distance']), float(last['soc_start']), float(last['soc'])))
    if len(reg) >= 2:
        n = len(reg)
        xs = [r[0] for r in reg]
        ys = [r[1] for r in reg]
        mx, my = sum(xs) / n, sum(ys) / n
        b = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
        a = my - b * mx
        dist = sum(r[2] for r in reg) / n
        print('R101 regression over %d runs (soc_start %s): m_fuel = %.5f kg %+.4g kg/J E_stored' % (n, [r[3] for r in reg], a, b))
        print('  FE at E_stored = 0: %.4f l/100 km; s = -LHV dm/dE = %.3f' % (a / RHO * 1e3 / (dist / 1e5), -b * LHV))
        for r in reg:
            print('  soc_start %.3f -> soc %.4f, E_stored %.1f kJ, fuel %.2f g' % (r[3], r[4], r[0] / 1e3, r[1] * 1e3))


if __name__ == '__main__':
    main(sys.argv[1:])
