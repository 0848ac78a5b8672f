"""Each FMU alone in fmpy's co-simulation master (fmpy.simulate_fmu, output_interval = 1e-4 s).

PiezoStage is driven by an input signal and compared against the exact zero-order-hold solution
(fmutest.Duhem). How fmpy applies inputs in CoSimulation (fmpy 0.3.32, simulation.simulateCS): once per
communication point t_k, before fmi2DoStep(t_k, h), it sets Input.interpolate(t_k, after_event=True):
linear interpolation in the table, except at a time listed twice (an "input event") where it takes the
second (right-hand) value. So
  - a staircase given with each jump as two rows at the same time reaches the FMU exactly as a ZOH
    signal (and as the value held in between: the rows around a plateau are equal);
  - a signal sampled exactly on the communication grid (rows t_k = k h, the same float products fmpy
    computes) is set to its sample values: interpolation weights are exactly 0 and 1.
Both are checked, and the plant's v_amp / amp_gain shows the u it really held.

Prints one JSON document: per FMU and case, the largest deviations and whether every output is finite.
"""
import argparse
import contextlib
import io
import math

import numpy as np
from fmpy import read_model_description, simulate_fmu

from fmutest import Duhem, emit, fmu_path, start_values

H = 1e-4


MESSAGES = io.StringIO()  # whatever fmpy prints (warnings): reported, the test expects none


def quiet():
    return contextlib.redirect_stdout(MESSAGES)


def finite(result, names):
    return all(bool(np.all(np.isfinite(result[n]))) for n in names)


def plant_case(path, md, t, u, stop):
    """Simulate PiezoStage with input table (t, u) and compare with the ZOH solution on the grid."""
    p = start_values(md)
    outputs = ["x", "h", "v_amp", "x_true"]
    signals = np.array(list(zip(t, u, np.zeros(len(t)))),
                       dtype=[("time", np.double), ("u", np.double), ("phi", np.double)])
    with quiet():
        res = simulate_fmu(path, fmi_type="CoSimulation", stop_time=stop, output_interval=H,
                           input=signals, output=outputs)
    n = len(res) - 1  # rows t_0 .. t_n
    grid = np.arange(n + 1) * H
    # The u held over [t_k, t_k+1) is the table's right-hand value at t_k.
    events = set_times(t)
    held = [right_value(t, u, tk) if tk in events else float(np.interp(tk, t, u)) for tk in grid[:n]]
    xs, hs = Duhem(p).simulate(held, H, x=p["x0"], h=p["h0"], u_prev=p["u0"])
    applied = res["v_amp"][1:] / p["amp_gain"]  # v_amp after step k is amp_gain * (u held over step k)
    return {
        "steps": n,
        "t_end": float(res["time"][-1]),
        "grid_max_dev_s": float(np.max(np.abs(res["time"] - grid))),
        "max_dx_um": float(np.max(np.abs(res["x"] - np.array(xs)))),
        "max_dh": float(np.max(np.abs(res["h"] - np.array(hs)))),
        "max_du_applied": float(np.max(np.abs(applied - np.array(held)))),
        "x_true_equals_x": bool(np.array_equal(res["x"], res["x_true"])),
        "x_range_um": [float(np.min(res["x"])), float(np.max(res["x"]))],
        "finite": finite(res, outputs),
    }


def set_times(t):
    """Times listed twice (fmpy's input events)."""
    return {float(a) for a, b in zip(t[:-1], t[1:]) if a == b}


def right_value(t, u, tk):
    return float(u[int(np.searchsorted(t, tk, side="right")) - 1])


def plant(args):
    path = fmu_path("PiezoStage")
    md = read_model_description(path)
    out = {}
    # Staircase: a level every 10 ms, both directions, large and small jumps (major and minor loops).
    levels = [2.0, 5.0, 9.0, 7.0, 3.0, 6.0, 1.0, 4.0, 8.5, 0.5, 0.0]
    seg = 100  # steps per level
    t, u = [0.0], [levels[0]]
    for i in range(1, len(levels)):
        tj = i * seg * H
        t += [tj, tj]
        u += [levels[i - 1], levels[i]]
    stop = len(levels) * seg * H
    t.append(stop)
    u.append(levels[-1])
    out["staircase"] = plant_case(path, md, np.array(t), np.array(u), stop)
    # Sampled sinusoid with a faster ripple (reversals inside the loop), on the communication grid.
    n = int(round(args.sine_time / H))
    tg = np.arange(n + 1) * H
    ug = 4.5 - 3.5 * np.cos(2 * math.pi * 20 * tg) + 0.8 * np.sin(2 * math.pi * 130 * tg)
    out["sine"] = plant_case(path, md, tg, ug, n * H)
    return out


def controller():
    path = fmu_path("StageController")
    outputs = ["u", "e", "sigma", "h_hat", "u1", "u2"]
    stop = 0.05
    tg = np.arange(int(round(stop / H)) + 1) * H
    xr = 18 * np.sin(2 * math.pi * 20 * tg - math.pi / 2) + 18
    dxr = 18 * 2 * math.pi * 20 * np.cos(2 * math.pi * 20 * tg - math.pi / 2)
    signals = np.array(list(zip(tg, xr, dxr, 0.95 * xr)),
                       dtype=[("time", np.double), ("x_ref", np.double), ("dx_ref", np.double), ("x_meas", np.double)])
    out = {}
    for name, alg in (("PID", 1), ("SMC", 2), ("FOSMC", 3)):
        with quiet():
            res = simulate_fmu(path, fmi_type="CoSimulation", stop_time=stop, output_interval=H, input=signals,
                               output=outputs, start_values={"algorithm": alg})
        # e after step k is x_ref(t_k) - x_meas(t_k): the inputs fmpy set at t_k.
        e_expected = (xr - 0.95 * xr)[:len(res) - 1]
        out[name] = {
            "steps": len(res) - 1,
            "finite": finite(res, outputs),
            "u_range": [float(np.min(res["u"])), float(np.max(res["u"]))],
            "max_de_um": float(np.max(np.abs(res["e"][1:] - e_expected))),
        }
    return out


def trajectory():
    path = fmu_path("TrajectoryGenerator")
    with quiet():
        res = simulate_fmu(path, fmi_type="CoSimulation", stop_time=0.05, output_interval=H,
                           output=["x_ref", "dx_ref"])
    t = res["time"]
    w = 2 * math.pi * 1.0  # defaults: 18 sin(2 pi 1 t - pi/2) + 18
    return {
        "steps": len(res) - 1,
        "finite": finite(res, ["x_ref", "dx_ref"]),
        # the output at a communication point may be the value at t or at t + h: report both
        "max_dev_at_t_um": float(np.max(np.abs(res["x_ref"] - (18 * np.sin(w * t - math.pi / 2) + 18)))),
        "max_dev_at_t_plus_h_um": float(np.max(np.abs(res["x_ref"] - (18 * np.sin(w * (t + H) - math.pi / 2) + 18)))),
        "max_dev_dx_at_t": float(np.max(np.abs(res["dx_ref"] - 18 * w * np.cos(w * t - math.pi / 2)))),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sine-time", type=float, default=0.1, help="length of the PiezoStage sine run (s)")
    args = ap.parse_args()
    out = {"PiezoStage": plant(args), "StageController": controller(), "TrajectoryGenerator": trajectory()}
    out["fmpy_messages"] = MESSAGES.getvalue()
    emit(out)


if __name__ == "__main__":
    main()
