"""The closed loop of closed_loop.py (StageController then PiezoStage, h = 1e-4 s per sample) three ways:
through the FMI 2.0 FMUs (closed_loop.run), through the FMI 3.0 Co-Simulation FMUs (fmpy.fmi3.FMU3Slave,
one doStep per sample), and with the controller in Scheduled Execution (StageControllerSE.fmu through
fmpy.fmi3.FMU3ScheduledExecution, one activateModelPartition of its sample clock per sample; the plant stays
an FMU3Slave).

Per sample k, t_k = k h, as in closed_loop.py:
    controller: set x_ref(t_k), dx_ref(t_k), x_meas; doStep(t_k, h) or activateModelPartition(clock, t_k); get u
    plant: set u; doStep(t_k, h); get x
    e_k = x_ref(t_k) - x_meas

By hand:   .venv/bin/python tests/python/closed_loop3.py --freq 1 100
For tests: --json: one JSON document with every e_k and u_k of each loop.
The FMI 3.0 FMUs come from PIEZO_FMU3_DIR, else <CARGO_TARGET_DIR or target>/fmu3.
"""
import argparse
import contextlib
import io
import math
import os
import shutil
import sys
import zipfile
from xml.etree import ElementTree

from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3ScheduledExecution, FMU3Slave

import closed_loop
from fmutest import ROOT, emit, variables

FMU3_DIR = os.environ.get("PIEZO_FMU3_DIR") or os.path.join(
    os.environ.get("CARGO_TARGET_DIR") or os.path.join(ROOT, "target"), "fmu3")


class Unit3:
    """One FMI 3.0 FMU unzipped once and instantiated per run, as closed_loop.Unit."""

    def __init__(self, file_name):
        self.path = os.path.join(FMU3_DIR, file_name + ".fmu")
        if not os.path.isfile(self.path):
            sys.exit(f"{self.path} is missing: run `cargo run --release -p harness -- package` first")
        self.md = read_model_description(self.path)
        self.dir = extract(self.path)
        self.vars = variables(self.md)
        self.vr = {n: v.valueReference for n, v in self.vars.items()}
        self.scheduled = self.md.scheduledExecution is not None
        interface = self.md.scheduledExecution if self.scheduled else self.md.coSimulation
        self.identifier = interface.modelIdentifier

    def clock_interval(self, name):
        """intervalDecimal of a clock, from the XML itself (fmpy 0.3 does not read that attribute)."""
        with zipfile.ZipFile(self.path) as z:
            root = ElementTree.fromstring(z.read("modelDescription.xml"))
        clock = root.find(f"ModelVariables/Clock[@name='{name}']")
        if clock is None or clock.get("intervalVariability") != "constant":
            sys.exit(f"{self.path}: no clock {name} of constant interval")
        return float(clock.get("intervalDecimal"))

    def instantiate(self, instance_name):
        cls = FMU3ScheduledExecution if self.scheduled else FMU3Slave
        fmu = cls(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=self.identifier,
                  instanceName=instance_name)
        fmu.instantiate()
        fmu.enterInitializationMode(startTime=0.0)
        return fmu

    def close(self):
        shutil.rmtree(self.dir, ignore_errors=True)


def run3(ctl_unit, plant_unit, algorithm, freq, h):
    """e_k and u_k of the FMI 3.0 loop, the samples of closed_loop.run (window and length alike)."""
    ctl = ctl_unit.instantiate("controller")
    ctl.setInt64([ctl_unit.vr["algorithm"]], [closed_loop.ALGORITHMS[algorithm]])
    ctl.exitInitializationMode()
    plant = plant_unit.instantiate("plant")
    plant.exitInitializationMode()
    clock = None
    if ctl_unit.scheduled:
        clock = ctl_unit.vr["sample_clock"]
        interval = ctl_unit.clock_interval("sample_clock")
        if interval != h:
            sys.exit(f"the sample clock's interval {interval} is not the step {h}")
    c_in = [ctl_unit.vr[n] for n in ("x_ref", "dx_ref", "x_meas")]
    c_u = [ctl_unit.vr["u"]]
    p_in, p_x = [plant_unit.vr["u"]], [plant_unit.vr["x"]]
    periods = max(1, math.ceil(0.1 * freq))
    n = round(1.0 / (freq * h)) + round(periods / (freq * h))
    w = 2 * math.pi * freq
    x = plant.getFloat64(p_x)[0]
    es, us = [], []
    for k in range(n):
        t = k * h
        xr = 18.0 * math.sin(w * t - math.pi / 2) + 18.0
        dxr = 18.0 * w * math.cos(w * t - math.pi / 2)
        ctl.setFloat64(c_in, [xr, dxr, x])
        if clock is None:
            event, terminate, early, last = ctl.doStep(currentCommunicationPoint=t, communicationStepSize=h)
            if event or terminate or early or abs(last - (t + h)) > 1e-12 * max(1.0, t):
                sys.exit(f"fmi3DoStep outputs at t = {t}: {(event, terminate, early, last)}")
        else:
            ctl.activateModelPartition(clock, t)
        u = ctl.getFloat64(c_u)[0]
        # time (the independent variable): the end of the step, or the activation
        if k % 1000 == 0 and ctl.getFloat64([ctl_unit.vr["time"]])[0] != (t if clock is not None else t + h):
            sys.exit(f"time of the controller after the sample at t = {t}: {ctl.getFloat64([ctl_unit.vr['time']])}")
        plant.setFloat64(p_in, [u])
        plant.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        es.append(xr - x)
        us.append(u)
        x = plant.getFloat64(p_x)[0]
    for fmu in (ctl, plant):
        fmu.terminate()
        fmu.freeInstance()
    return es, us


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--freq", type=float, nargs="+", default=[1.0], help="reference frequencies (Hz)")
    ap.add_argument("--h", type=float, default=1e-4, help="communication step = sample time (s)")
    ap.add_argument("--json", action="store_true", help="print one JSON document instead of a table")
    args = ap.parse_args()

    messages = io.StringIO()
    runs = []
    with contextlib.redirect_stdout(messages):  # fmpy prints its warnings; report them, do not mix them in
        units2 = (closed_loop.Unit("StageController"), closed_loop.Unit("PiezoStage"))
        cs, se, plant = Unit3("StageController"), Unit3("StageControllerSE"), Unit3("PiezoStage")
        try:
            for f in args.freq:
                for a in closed_loop.ALGORITHMS:
                    r2 = closed_loop.run(*units2, a, f, args.h, None, True)
                    e_cs, u_cs = run3(cs, plant, a, f, args.h)
                    e_se, u_se = run3(se, plant, a, f, args.h)
                    runs.append({"algorithm": a, "freq_hz": f, "fmi2": {"e": r2["e"], "u": r2["u"]},
                                 "fmi3_cs": {"e": e_cs, "u": u_cs}, "fmi3_se": {"e": e_se, "u": u_se}})
        finally:
            for u in (*units2, cs, se, plant):
                u.close()
    if args.json:
        emit({"runs": runs, "fmpy_messages": messages.getvalue()})
        return
    sys.stdout.write(messages.getvalue())
    print(f"{'f [Hz]':>7} {'algorithm':>9} {'steps':>6} {'max|u3cs-u2|':>13} {'max|u3se-u2|':>13} {'max|e3se-e2|':>13}")
    for r in runs:
        d = {k: max(abs(a - b) for a, b in zip(r[k]["u"], r["fmi2"]["u"])) for k in ("fmi3_cs", "fmi3_se")}
        de = max(abs(a - b) for a, b in zip(r["fmi3_se"]["e"], r["fmi2"]["e"]))
        print(f"{r['freq_hz']:7g} {r['algorithm']:>9} {len(r['fmi2']['u']):6d} {d['fmi3_cs']:13.3g} "
              f"{d['fmi3_se']:13.3g} {de:13.3g}")


if __name__ == "__main__":
    main()
