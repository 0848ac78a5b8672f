"""Each FMI 3.0 Co-Simulation FMU (target/fmu3) alone in fmpy's master (fmpy.simulate_fmu, output_interval
= 1e-4 s) beside its FMI 2.0 twin (target/fmu) with the same input table: the two results, output by
output. PiezoStage gets a staircase u, StageController a sine reference and a lagging measurement,
TrajectoryGenerator no input.

Prints one JSON document: per FMU, for each output, whether every sample is the same f64 in both results,
the largest difference, and the output's range in the FMI 2.0 result (a constant output would compare
nothing).
"""
import contextlib
import io
import os

import numpy as np
from fmpy import simulate_fmu

from fmutest import ROOT, emit, fmu_path

H = 1e-4
STOP = 0.05
FMU3_DIR = os.environ.get("PIEZO_FMU3_DIR") or os.path.join(
    os.environ.get("CARGO_TARGET_DIR") or os.path.join(ROOT, "target"), "fmu3")

CASES = {
    "PiezoStage": (["x", "h", "v_amp", "x_true"], lambda t: {"u": np.floor(t / 0.01) + 1.0, "phi": 0.0 * t}),
    "StageController": (["u", "e", "sigma", "h_hat"], lambda t: {
        "x_ref": 18.0 - 18.0 * np.cos(2 * np.pi * 50 * t),
        "dx_ref": 18.0 * 2 * np.pi * 50 * np.sin(2 * np.pi * 50 * t),
        "x_meas": 17.0 - 17.0 * np.cos(2 * np.pi * 50 * (t - 1e-3)),
    }),
    "TrajectoryGenerator": (["x_ref", "dx_ref"], None),
}


def signals(make):
    if make is None:
        return None
    t = np.arange(round(STOP / H) + 1) * H  # on the communication grid: set exactly (simulate_alone.py)
    cols = make(t)
    dtype = [("time", np.double)] + [(n, np.double) for n in cols]
    return np.array(list(zip(t, *cols.values())), dtype=dtype)


def main():
    messages = io.StringIO()
    out = {}
    with contextlib.redirect_stdout(messages):
        for name, (outputs, make) in CASES.items():
            kw = dict(fmi_type="CoSimulation", stop_time=STOP, output_interval=H, output=outputs,
                      input=signals(make))
            r2 = simulate_fmu(fmu_path(name), **kw)
            r3 = simulate_fmu(os.path.join(FMU3_DIR, name + ".fmu"), **kw)
            out[name] = {"rows": [len(r2), len(r3)], "outputs": {
                o: {"identical": bool(np.array_equal(r2[o], r3[o])) and len(r2) == len(r3),
                    "max_diff": float(np.max(np.abs(r2[o] - r3[o]))) if len(r2) == len(r3) else None,
                    "range": float(np.max(r2[o]) - np.min(r2[o]))}
                for o in outputs}}
    emit({"fmus": out, "fmpy_messages": messages.getvalue()})


if __name__ == "__main__":
    main()
