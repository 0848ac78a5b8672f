"""Closed loop of the two FMUs in a short fmpy master: StageController then PiezoStage, each an
fmpy.fmi2.FMU2Slave, one communication step h = 1e-4 s per sample.

Per sample k, t_k = k h (never accumulated):
    x_meas = plant x at t_k;  controller: set x_ref(t_k), dx_ref(t_k), x_meas; doStep(t_k, h); get u
    plant: set u; doStep(t_k, h); get x (= x at t_k+1)
    e_k = x_ref(t_k) - x_meas
Reference x_ref = 18 sin(2 pi f t - pi/2) + 18 um (the paper's test signal). The controller's u is computed
from the inputs at t_k and held over [t_k, t_k+1): no computation delay.

Metrics (eqs. 41-43): RMS, MAX (um and % of the 36 um range, docs/design.md, "MAX % and the metric window"), MA of e_k over the window
t_k in [1/f, 1/f + W): the first period is dropped (transient from rest), W = max(1, ceil(0.1 f))
periods (1 Hz: 1 s; 50 Hz: 5 periods; 100 Hz: 10 periods) unless --periods is given.

By hand:   .venv/bin/python tests/python/closed_loop.py --freq 1 50 100
For tests: --json (one JSON document), --series (also every e_k and u_k).
"""
import argparse
import contextlib
import io
import math
import shutil
import sys

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fmutest import emit, fmu_path, metrics, start_values, variables

ALGORITHMS = {"PID": 1, "SMC": 2, "FOSMC": 3}


class Unit:
    """One FMU unzipped once and instantiated per run."""

    def __init__(self, name):
        self.path = fmu_path(name)
        self.md = read_model_description(self.path)
        self.dir = extract(self.path)
        self.vr = {n: v.valueReference for n, v in variables(self.md).items()}

    def instantiate(self, instance_name):
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance_name)
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        return fmu

    def close(self):
        shutil.rmtree(self.dir, ignore_errors=True)


def run(ctl_unit, plant_unit, algorithm, freq, h, periods, series):
    ctl = ctl_unit.instantiate("controller")
    ctl.setInteger([ctl_unit.vr["algorithm"]], [ALGORITHMS[algorithm]])
    ctl.exitInitializationMode()
    plant = plant_unit.instantiate("plant")
    plant.exitInitializationMode()

    c_in = [ctl_unit.vr[n] for n in ("x_ref", "dx_ref", "x_meas")]
    c_out = [ctl_unit.vr[n] for n in ("u", "h_hat", "sigma")]
    p_in = [plant_unit.vr["u"]]
    p_out = [plant_unit.vr[n] for n in ("x", "h")]

    if periods is None:
        periods = max(1, math.ceil(0.1 * freq))
    k0 = round(1.0 / (freq * h))  # first sample of the window: t = one period
    n = k0 + round(periods / (freq * h))
    w = 2 * math.pi * freq
    x = plant.getReal(p_out[:1])[0]
    err, sig, us, es = [], [], [], []
    u_min = u_max = None
    dh_max = 0.0
    finite = True
    for k in range(n):
        t = k * h
        xr = 18.0 * math.sin(w * t - math.pi / 2) + 18.0
        dxr = 18.0 * w * math.cos(w * t - math.pi / 2)
        ctl.setReal(c_in, [xr, dxr, x])
        ctl.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        u, h_hat, sigma = ctl.getReal(c_out)
        plant.setReal(p_in, [u])
        plant.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        x_next, h_plant = plant.getReal(p_out)
        e = xr - x
        if series:
            es.append(e)
            us.append(u)
        if k >= k0:
            err.append(e)
            sig.append(sigma)
            u_min = u if u_min is None else min(u_min, u)
            u_max = u if u_max is None else max(u_max, u)
        finite = finite and math.isfinite(u) and math.isfinite(x_next) and math.isfinite(h_hat)
        dh_max = max(dh_max, abs(h_hat - h_plant))
        x = x_next
    for fmu in (ctl, plant):
        fmu.terminate()
        fmu.freeInstance()
    m = metrics(err)
    out = {
        "algorithm": algorithm, "freq_hz": freq, "h": h, "steps": n,
        "window_s": [k0 * h, n * h], "window_samples": n - k0,
        **m,
        "sigma_max_um": max(abs(s) for s in sig),
        "u_range_v": [u_min, u_max],
        "max_h_hat_minus_h": dh_max,
        "finite": finite,
    }
    if series:
        out["e"] = es
        out["u"] = us
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--freq", type=float, nargs="+", default=[1.0], help="reference frequencies (Hz)")
    ap.add_argument("--algorithms", nargs="+", default=list(ALGORITHMS), choices=list(ALGORITHMS))
    ap.add_argument("--h", type=float, default=1e-4, help="communication step = sample time (s)")
    ap.add_argument("--periods", type=int, default=None, help="periods in the metrics window")
    ap.add_argument("--json", action="store_true", help="print one JSON document instead of a table")
    ap.add_argument("--series", action="store_true", help="include every e_k and u_k in the JSON")
    args = ap.parse_args()
    if not all(f > 0 and math.isfinite(f) for f in args.freq):
        ap.error("--freq: frequencies must be positive")
    if not (args.h > 0 and math.isfinite(args.h)):
        ap.error("--h must be positive")

    messages = io.StringIO()
    with contextlib.redirect_stdout(messages):  # fmpy prints its warnings; report them, do not mix them in
        ctl_unit, plant_unit = Unit("StageController"), Unit("PiezoStage")
        try:
            runs = [run(ctl_unit, plant_unit, a, f, args.h, args.periods, args.series)
                    for f in args.freq for a in args.algorithms]
        finally:
            ctl_unit.close()
            plant_unit.close()
    if args.json:
        params = {"plant": start_values(plant_unit.md), "controller": start_values(ctl_unit.md)}
        emit({"runs": runs, "params": params, "fmpy_messages": messages.getvalue()})
        return
    sys.stdout.write(messages.getvalue())
    print(f"fmpy closed loop, h = {args.h:g} s, x_ref = 18 sin(2 pi f t - pi/2) + 18 um, "
          "metrics over t in [1/f, 1/f + W)")
    print(f"{'f [Hz]':>7} {'algorithm':>9} {'window [s]':>15} {'RMS [um]':>10} {'MAX [um]':>10} "
          f"{'MAX [%]':>8} {'MA [um]':>10} {'u range [V]':>15}")
    for r in runs:
        print(f"{r['freq_hz']:7g} {r['algorithm']:>9} {r['window_s'][0]:7.4f}-{r['window_s'][1]:<7.4f} "
              f"{r['rms_um']:10.4g} {r['max_um']:10.4g} {r['max_pct']:8.3f} {r['ma_um']:10.4g} "
              f"{r['u_range_v'][0]:7.3f}-{r['u_range_v'][1]:<7.3f}")


if __name__ == "__main__":
    main()
