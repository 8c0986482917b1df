"""Write what ``cosim identify`` found: the cell file (the format of
``cosim/data/lfp_1p1ah.toml``, loadable by :func:`cosim.cell.load_cell`, every value with
a comment naming its source) and the report (markdown + one figure per fit).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["write_cell_file", "write_report"]


def _shown(path) -> str:
    """A path as shown in the files: relative to the working folder when inside it."""
    import os

    p = Path(str(path)).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return os.fspath(path)


def _arr(values, fmt):
    items = [fmt % v for v in values]
    return "[" + ",\n    ".join(", ".join(items[i:i + 10]) for i in range(0, len(items), 10)) + "]"


def write_cell_file(path: Path, ident) -> Path:
    """The cell file of an :class:`~cosim.identification.cell.Identification` (complete)."""
    src = ident.fmu.name
    c = ident.cell
    lim = ident.limits
    ocv, rc, th = ident.ocv, ident.rc1, ident.thermal
    p0 = ident.pulse_ref
    lim_src = {k: ("port map [limits]" if ident.limit_sources.get(k) == "map" else
                   "command line" if ident.limit_sources.get(k) == "cli" else
                   "DEFAULT of the project cell (not given: check the cell's data sheet)")
               for k in lim}
    rc2 = ident.rc2
    gain = (1.0 - rc2.rms_V / rc.rms_V) * 100.0 if rc.rms_V > 0 else 0.0
    hy = ident.hysteresis
    hyst_on = hy is not None and hy.detected and rc.hyst_gamma is not None
    # with hysteresis the estimator models it (hysteresis_mV, hysteresis_gamma below):
    # the model error left is the fit's residual (with its hysteresis term)
    ocv_error_V = math.hypot(rc.rms_V, ocv.error_V)
    hyst_err_note = (" (the pulse fit with its hysteresis term: the\n# estimator models the "
                     "hysteresis, hysteresis_mV and hysteresis_gamma below)" if hyst_on else "")
    hyst_tables = (f"""# hysteresis_mV: OCV hysteresis identified from {src}: half the difference of the rest
# voltages at SOC {hy.soc:g} after a charge and after a discharge ({hy.rest_s / 3600:g} h rests, drift left
# {hy.drift_V * 1e3:.3f} mV); the rest voltage is OCV + M h, h in [-1, 1] the branch (Plett's one-state model).
hysteresis_mV = {hy.M_V * 1e3:.4f}
# hysteresis_gamma: rate of h per unit of charge passed / capacity, identified from {src}: the
# pulse fits' hysteresis term (h' = -|gamma I / Q| (h + sgn I)).
hysteresis_gamma = {rc.hyst_gamma:.5g}
""" if hyst_on else "")
    hyst_rc_note = (f"\n# The pulse fits carry an OCV hysteresis term (rate gamma = {rc.hyst_gamma:.4g}, "
                    f"change per pulse\n# {', '.join(f'{a * 1e3:.2f}' for a in rc.hyst_amp_V)} mV), which "
                    f"does not relax at rest." if rc.hyst_gamma is not None else "")
    mu_note = ("identified from the change of the rest voltage with temperature "
               f"({ident.entropy_note})" if ident.entropy_identified else
               f"ZEROS: {ident.entropy_note}")
    text = f"""# Cell file identified from {src} by `cosim identify` (port map {_shown(ident.map_source)}).
# Same format as cosim/data/lfp_1p1ah.toml; load with cosim.cell.load_cell(path).
# SI units inside; the source of each value is in its comment. Report: {ident.report_name}

[cell]
name = "{c['name']}"

[electrical]
# Q [C]: identified from {src}: charge of a C/{ident.slow_rate_h:g} CC-CV charge from empty
# (CV at V_min) to full (CV at V_max); the C/{ident.slow_rate_h:g} discharge before it moved
# {ocv.Q_dis:.6g} C ({(ocv.Q_dis / ocv.Q_ch - 1) * 100:+.3f} %).
capacity_C = {ocv.capacity_C:.8g}
# R1*C1 [s]: identified from {src}: best one-RC fit of {len(ident.pulses_T1)} current pulse(s)
# ({ident.pulse_desc}), fit residual {rc.rms_V * 1e3:.3f} mV RMS; a second RC pair
# would give {rc2.rms_V * 1e3:.3f} mV ({gain:.0f} % less; taus {rc2.tau[0]:.4g} s, {rc2.tau[1]:.4g} s).{hyst_rc_note}
tau_RC_s = {rc.tau[0]:.8g}
# C1 [F]: identified from {src}: same fit (R1 = {rc.R[0]:.6g} Ohm).
C1_F = {rc.C[0]:.8g}
# R0 [Ohm]: identified from {src}: resistance 1 s after a {p0.I:+.4g} A step from rest at
# SOC {p0.soc0:.2f}, {p0.T_K - 273.15:.1f} degC (the controller's sampling period), OCV change removed.
R0_ohm = {p0.R0:.8g}

[thermal]
# m*cp and h*A are what the lumped model (Eq. 7) uses; a simulation identifies the products:
# heat capacity = mass_kg * cp_J_per_kgK, conductance = h_W_per_m2K * area_m2.
# mass_kg: 1 kg by convention (cp_J_per_kgK then is the heat capacity in J/K).
mass_kg = 1.0
# cp [J/(kg K)]: identified from {src}: heater ({ident.heater_W:.4g} W) and coolant
# (+{ident.coolant_step_K:g} K) steps at rest, fit residual {th.rms_K * 1e3:.2f} mK RMS
# (m*cp = {th.mCp:.6g} J/K, tau = {th.tau_s:.5g} s).
cp_J_per_kgK = {th.mCp:.8g}
# h [W/(m^2 K)]: identified from {src}: same fit (h*A = {th.hA:.6g} W/K).
h_W_per_m2K = {th.hA:.8g}
# area_m2: 1 m^2 by convention (h_W_per_m2K then is the conductance in W/K).
area_m2 = 1.0
# T_ambient [K]: the plant's rest temperature at the start of the identification.
T_ambient_K = {ident.T_ambient:.6g}

[limits]
# ratings a simulation cannot identify (source in each comment)
# V_min_V: {lim_src['V_min_V']}
V_min_V = {lim['V_min_V']}
# V_max_V: {lim_src['V_max_V']}
V_max_V = {lim['V_max_V']}
# I_charge_max_A: {lim_src['I_charge_max_A']}
I_charge_max_A = {lim['I_charge_max_A']}
# T_charge_max_K: {lim_src['T_charge_max_K']}
T_charge_max_K = {lim['T_charge_max_K']}
# T_safe_max_K: {lim_src['T_safe_max_K']}
T_safe_max_K = {lim['T_safe_max_K']}

[tables]
# ocv_V: identified from {src}: pseudo-OCV, the mean of the C/{ident.slow_rate_h:g} charge and
# discharge curves (half gap {np.median(ocv.half_gap) * 1e3:.2f} mV median), SOC by coulomb
# counting between the CV ends; end points = V_min, V_max by definition of the SOC window.
# dOCV_dT_mV_per_K: {mu_note}.
# ocv_error_mV: bound on the model's rest-voltage error seen by the estimator, identified
# from {src}: the one-RC model's residual on the 1C pulses ({rc.rms_V * 1e3:.3f} mV RMS:
# polarisation it does not describe reads as an OCV bias while charging) and the table's
# own uncertainty ({ocv.error_V * 1e3:.3f} mV: RMS deviation of the low-rate half gap from
# its median over SOC 0.05-0.95){hyst_err_note}, in quadrature.
ocv_error_mV = {ocv_error_V * 1e3:.4f}
{hyst_tables}soc = {_arr(ocv.soc, '%.2f')}
ocv_V = {_arr(ocv.ocv, '%.6f')}
dOCV_dT_mV_per_K = {_arr(ident.mu_table * 1e3, '%.5f')}

[identified]
# information beyond the cell-file format (not read by cosim.cell.load_cell)
R0_by_pulse_ohm = {_arr([p.R0 for p in ident.pulses], '%.6g')}
R0_pulse_soc = {_arr([p.soc0 for p in ident.pulses], '%.3f')}
R0_pulse_T_K = {_arr([p.T_K for p in ident.pulses], '%.2f')}
R0_arrhenius_K = {ident.arrhenius_K if ident.arrhenius_K is not None else 'nan'}
rc1_rms_mV = {rc.rms_V * 1e3:.6g}
rc2_rms_mV = {rc2.rms_V * 1e3:.6g}
rc2_R_ohm = {_arr(rc2.R, '%.6g')}
rc2_tau_s = {_arr(rc2.tau, '%.6g')}
{_hyst_lines(ident)}"""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def _hyst_lines(ident) -> str:
    """[identified] lines of the hysteresis test (empty when it did not run)."""
    h = ident.hysteresis
    if h is None:
        return ""
    out = (f"# OCV hysteresis: rest voltages at SOC {h.soc:g} after a charge / a discharge "
           f"(each after {h.rest_s / 3600:g} h rest)\n"
           f"hysteresis_mV = {h.M_V * 1e3:.6g}\nhysteresis_resolved = {'true' if h.detected else 'false'}\n"
           f"hysteresis_rest_drift_mV = {h.drift_V * 1e3:.6g}\n")
    if ident.rc1 is not None and ident.rc1.hyst_gamma is not None:
        out += f"hysteresis_gamma = {ident.rc1.hyst_gamma:.6g}\n"
    return out


def _fig_ocv(ident, out: Path):
    from cosim import plots

    fig, ax = plots.panels(2, title=f"Pseudo-OCV of {ident.fmu.name}")
    o = ident.ocv
    ax[0].plot(o.soc_ch, o.V_ch, lw=0.8, label="C/%g charge" % ident.slow_rate_h)
    ax[0].plot(o.soc_dis, o.V_dis, lw=0.8, label="C/%g discharge" % ident.slow_rate_h)
    ax[0].plot(o.soc, o.ocv, "k.", ms=2, label="OCV table (their mean)")
    lim = ident.limits
    plots.limit_line(ax[0], lim["V_max_V"], f"V_max = {lim['V_max_V']:g} V (rating)", va="top", side="left")
    plots.limit_line(ax[0], lim["V_min_V"], f"V_min = {lim['V_min_V']:g} V (rating)", side="right")
    ax[0].set_ylabel("V [V]")
    ax[0].legend(fontsize=8, loc="center right")  # below the plateau, above V_min
    ax[1].plot(o.soc, o.half_gap * 1e3)
    ax[1].set_ylabel("half the charge -\ndischarge gap [mV]")
    ax[1].set_xlabel("SOC [1]")
    plots.save(fig, out)


def _fig_pulses(ident, out: Path):
    """One panel per pulse temperature (the long pulses at the reference temperature, the
    short ones warmer): measured overpotential solid, the 1-RC fit dashed, the 2-RC fit
    dotted; the legends outside the axes, clear of the relaxation."""
    from matplotlib.lines import Line2D

    from cosim import plots
    from cosim.identification.fits import _unit_response, hysteresis_response

    temps = sorted({round(p.T_K, 1) for p in ident.pulses})
    fig, axes = plots.panels(len(temps), title=f"Current pulses of {ident.fmu.name}: "
                                               f"overpotential and fits", width=9.0,
                             height_per=2.8, sharex=False)
    for ax, T in zip(axes, temps):
        for p in (q for q in ident.pulses if round(q.T_K, 1) == T):
            line, = ax.plot(p.t, p.eta * 1e3, lw=1.0, label=p.label.split(",")[0])
            for fit, ls in ((ident.rc1, "--"), (ident.rc2, ":")):
                if fit is None:
                    continue
                model = p.R0 * np.concatenate([[0.0], p.I_seq])
                for R, tau in zip(fit.R, fit.tau):
                    model = model + R * _unit_response(p.I_seq, p.step_s, tau)
                if fit.hyst_gamma is not None and p in ident.pulses_T1:
                    A = fit.hyst_amp_V[ident.pulses_T1.index(p)]
                    Q = ident.ocv.capacity_C
                    model = model + A * np.concatenate([[0.0], hysteresis_response(p, Q, fit.hyst_gamma)])
                ax.plot(p.t, model * 1e3, ls, color=line.get_color(), lw=1.0)
        ax.set_title(f"pulses from rest at {T - 273.15:.1f} degC", fontsize=9, loc="left")
        ax.set_ylabel("OCV - V_t [mV]")
        ax.set_xlabel("time from the start of the pulse [s]")
        first = ax.legend(title="measured", fontsize=7, title_fontsize=7, loc="upper left",
                          bbox_to_anchor=(1.01, 1.0))
        ax.add_artist(first)
        ax.legend(handles=[Line2D([], [], color="grey", lw=1.0, label="measured"),
                           Line2D([], [], color="grey", lw=1.0, ls="--", label="1 RC pair fit"),
                           Line2D([], [], color="grey", lw=1.0, ls=":", label="2 RC pairs fit")],
                  fontsize=7, loc="lower left", bbox_to_anchor=(1.01, 0.0))
    plots.save(fig, out)


def _fig_thermal(ident, out: Path):
    from cosim import plots

    th = ident.thermal
    fig, ax = plots.panels(1, title=f"Heater and coolant steps of {ident.fmu.name}")
    ax[0].plot(th.t / 60.0, th.T, label="plant")
    ax[0].plot(th.t / 60.0, th.T_model, "--", label="lumped fit (m*cp, h*A)")
    plots.kelvin_axis(ax[0], "T [K]")  # K as in the cell file
    ax[0].set_xlabel("time [min]")
    plots.legend_above(ax[0], ncol=2, fontsize=8)
    plots.save(fig, out)


def _fig_entropy(ident, out: Path):
    from cosim import plots

    fig, ax = plots.panels(1, title=f"Rest-voltage temperature coefficient of {ident.fmu.name}")
    if ident.entropy_points:
        s, mu = zip(*ident.entropy_points)
        ax[0].plot(s, np.array(mu) * 1e3, "o", label="measured (rest voltages at two temperatures)")
    ax[0].plot(ident.ocv.soc, ident.mu_table * 1e3, "-", label="the cell file's table")
    ax[0].set_ylabel("dOCV/dT [mV/K]")
    ax[0].set_xlabel("SOC [1]")
    plots.legend_above(ax[0], ncol=2, fontsize=8)
    plots.save(fig, out)


def write_report(path: Path, ident) -> Path:
    """Markdown report (what was measured, so far) and its figures next to it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stem = path.stem
    lines = [f"# Identification of {ident.fmu.name}", "",
             f"Port map: `{_shown(ident.map_source)}`. Wall time {ident.wall_s:.1f} s "
             f"({ident.sim_hours:.1f} h simulated in {ident.n_steps} plant steps).", ""]
    if ident.error:
        lines += ["**Identification stopped:** " + ident.error, ""]
    if ident.warnings:
        lines += ["Warnings:", ""] + [f"* {w}" for w in ident.warnings] + [""]
    lines += ["| experiment | base step [s] | simulated [h] | steps | V_t max - V_max [mV] | "
              "V_min - V_t min [mV] |", "| --- | --- | --- | --- | --- | --- |"]
    for e in ident.experiments:
        over, under = e.get("V_over_V"), e.get("V_under_V")
        lines.append(f"| {e['name']} | {e['step_s']:g} | {e['sim_h']:.2f} | {e['steps']} | "
                     f"{'' if over is None else f'{over * 1e3:.2f}'} | "
                     f"{'' if under is None else f'{under * 1e3:.2f}'} |")
    over, under = ident.excursion_V
    if ident.experiments:
        worst = max(over, under)
        lines += ["", f"Largest excursion of the measured voltage beyond the window "
                      f"[{ident.limits['V_min_V']:g}, {ident.limits['V_max_V']:g}] V: "
                      f"{worst * 1e3:+.2f} mV (above V_max {over * 1e3:+.2f} mV, below V_min "
                      f"{under * 1e3:+.2f} mV; negative: inside). Every current passes the cycler's "
                      f"limiter, which holds it within 2 mV (cosim/cycler.py)."]
    lines.append("")
    figs = []
    if ident.ocv is not None:
        o = ident.ocv
        lines += ["## Capacity and pseudo-OCV", "",
                  f"C/{ident.slow_rate_h:g} charge (empty to full) {o.Q_ch:.2f} C ({o.Q_ch / 3600:.4f} Ah), "
                  f"discharge before it {o.Q_dis:.2f} C; half gap (low-rate overpotential) median "
                  f"{np.median(o.half_gap) * 1e3:.2f} mV.", ""] + [f"* {n}" for n in o.notes]
        try:
            _fig_ocv(ident, path.parent / f"{stem}_ocv.png")
            figs.append(("ocv", f"{stem}_ocv.png"))
        except Exception as e:  # noqa: BLE001 - a figure must not lose the report
            lines.append(f"(figure failed: {e})")
    if ident.pulses:
        lines += ["", "## Current pulses", "",
                  "| pulse | SOC | T [degC] | I [A] | R0 (1 s) [mOhm] |", "| --- | --- | --- | --- | --- |"]
        for p in ident.pulses:
            lines.append(f"| {p.label} | {p.soc0:.3f} | {p.T_K - 273.15:.1f} | {p.I:+.3f} | {p.R0 * 1e3:.3f} |")
        if ident.rc1 is not None:
            r1, r2 = ident.rc1, ident.rc2
            lines += ["", f"One RC pair: R1 = {r1.R[0] * 1e3:.3f} mOhm, tau = {r1.tau[0]:.1f} s, residual "
                          f"{r1.rms_V * 1e3:.3f} mV RMS. Two RC pairs: R = "
                          f"{', '.join(f'{x * 1e3:.3f}' for x in r2.R)} mOhm, tau = "
                          f"{', '.join(f'{x:.1f}' for x in r2.tau)} s, residual {r2.rms_V * 1e3:.3f} mV "
                          f"({(1 - r2.rms_V / r1.rms_V) * 100 if r1.rms_V > 0 else 0:.0f} % less)."]
        if ident.arrhenius_K is not None:
            lines += ["", f"R0 between the two temperatures: Arrhenius temperature "
                          f"{ident.arrhenius_K:.0f} K (R0 = R0_ref exp(B (1/T - 1/T_ref)))."]
        try:
            _fig_pulses(ident, path.parent / f"{stem}_pulses.png")
            figs.append(("pulses", f"{stem}_pulses.png"))
        except Exception as e:  # noqa: BLE001
            lines.append(f"(figure failed: {e})")
    if ident.hysteresis is not None:
        h = ident.hysteresis
        lines += ["", "## OCV hysteresis", "",
                  f"Rest voltage at SOC {h.soc:g} after a 1C charge of {h.move * 100:g} % of Q "
                  f"{h.V_up:.5f} V, after a discharge {h.V_down:.5f} V (each after {h.rest_s / 3600:g} h "
                  f"rest; largest drift over the last {h.window_s / 60:g} min {h.drift_V * 1e3:.3f} mV): "
                  f"M = {h.M_V * 1e3:.3f} mV, "
                  + (f"resolved: the pulse fits carry a hysteresis term (rate gamma = "
                     f"{ident.rc1.hyst_gamma:.4g}); the cell file carries M and gamma for the "
                     f"estimator's hysteresis state."
                     if h.detected and ident.rc1 is not None and ident.rc1.hyst_gamma is not None else
                     "resolved." if h.detected else
                     f"not resolved (floor {h.floor_V * 1e3:g} mV, 3 x drift): no hysteresis term.")]
    if ident.thermal is not None:
        th = ident.thermal
        lines += ["", "## Thermal", "", f"m*cp = {th.mCp:.4g} J/K, h*A = {th.hA:.5g} W/K, tau = "
                                       f"{th.tau_s:.1f} s, residual {th.rms_K * 1e3:.2f} mK RMS."]
        try:
            _fig_thermal(ident, path.parent / f"{stem}_thermal.png")
            figs.append(("thermal", f"{stem}_thermal.png"))
        except Exception as e:  # noqa: BLE001
            lines.append(f"(figure failed: {e})")
    if ident.mu_table is not None and ident.ocv is not None:
        lines += ["", "## Entropic coefficient", "", ident.entropy_note]
        try:
            _fig_entropy(ident, path.parent / f"{stem}_entropy.png")
            figs.append(("entropy", f"{stem}_entropy.png"))
        except Exception as e:  # noqa: BLE001
            lines.append(f"(figure failed: {e})")
    lines += [""] + [f"![{n}]({f})" for n, f in figs]
    if ident.cell_path is not None:
        lines += ["", f"Cell file: `{Path(ident.cell_path).name}` (beside this report)."]
    path.write_text("\n".join(lines) + "\n")
    return path
