"""StageController with algorithm = AFOSMC in a closed loop with PiezoStage, in fmpy (FMU2Slave), and its
FMU state through the C ABI of the packaged FMUs:

1. run the loop with a disturbance step on the plant's `phi` input (0 -> PHI um/s at T_STEP) for N1 steps,
   so that the controller's phi_hat is adapting;
2. fmi2GetFMUstate + fmi2SerializeFMUstate of both FMUs (mid-adaptation), continue N2 steps: reference;
3. two fresh instances fmi2DeSerializeFMUstate + fmi2SetFMUstate those bytes and run the same N2 steps;
4. the first instances fmi2Reset, are initialised again with the same parameters and rerun all N1 + N2
   steps from the start.

Every controller output (u, e, sigma, h_hat, u1, u2, phi_hat) and the plant's x are compared as the bits of
their doubles. Prints one JSON document.
"""
import math
import struct

from fmutest import emit

from closed_loop import Unit

H = 1e-4
PHI = 500.0
T_STEP = 0.05
N1, N2 = 700, 700
C_OUT = ("u", "e", "sigma", "h_hat", "u1", "u2", "phi_hat")


def bits(v):
    return struct.unpack("<Q", struct.pack("<d", v))[0]


def init(ctl_unit, plant_unit):
    ctl = ctl_unit.instantiate("controller")
    ctl.setInteger([ctl_unit.vr["algorithm"]], [4])
    ctl.exitInitializationMode()
    plant = plant_unit.instantiate("plant")
    plant.exitInitializationMode()
    return ctl, plant


def steps(ctl, plant, cu, pu, k0, n):
    """n samples from k0 of the paper's 50 Hz sine with the phi step; the controller's outputs and x."""
    c_in = [cu.vr[v] for v in ("x_ref", "dx_ref", "x_meas")]
    c_out = [cu.vr[v] for v in C_OUT]
    p_in = [pu.vr["u"], pu.vr["phi"]]
    x = plant.getReal([pu.vr["x"]])[0]
    w = 2 * math.pi * 50.0
    rows = []
    for k in range(k0, k0 + n):
        t = k * H
        ctl.setReal(c_in, [18.0 * math.sin(w * t - math.pi / 2) + 18.0, 18.0 * w * math.cos(w * t - math.pi / 2), x])
        ctl.doStep(currentCommunicationPoint=t, communicationStepSize=H)
        out = ctl.getReal(c_out)
        plant.setReal(p_in, [out[0], PHI if t >= T_STEP - 1e-12 else 0.0])
        plant.doStep(currentCommunicationPoint=t, communicationStepSize=H)
        x = plant.getReal([pu.vr["x"]])[0]
        rows.append([bits(v) for v in out] + [bits(x)])
    return rows


def first_difference(a, b):
    for i, (ra, rb) in enumerate(zip(a, b)):
        if ra != rb:
            return i
    return None if len(a) == len(b) else min(len(a), len(b))


def main():
    cu, pu = Unit("StageController"), Unit("PiezoStage")
    ctl, plant = init(cu, pu)
    head = steps(ctl, plant, cu, pu, 0, N1)
    phi_vr = cu.vr["phi_hat"]
    phi_mid = ctl.getReal([phi_vr])[0]
    blobs = []
    for fmu in (ctl, plant):
        s = fmu.getFMUstate()
        blobs.append(fmu.serializeFMUstate(s))
        fmu.freeFMUstate(s)
    reference = steps(ctl, plant, cu, pu, N1, N2)
    phi_end = ctl.getReal([phi_vr])[0]

    ctl2, plant2 = init(cu, pu)
    for fmu, blob in ((ctl2, blobs[0]), (plant2, blobs[1])):
        s = fmu.deSerializeFMUstate(blob)
        fmu.setFMUstate(s)
        fmu.freeFMUstate(s)
    phi_restored = ctl2.getReal([phi_vr])[0]
    restored = steps(ctl2, plant2, cu, pu, N1, N2)

    for fmu in (ctl, plant):
        fmu.reset()
    for fmu in (ctl, plant):
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
    ctl.setInteger([cu.vr["algorithm"]], [4])
    phi_after_reset = ctl.getReal([phi_vr])[0]
    for fmu in (ctl, plant):
        fmu.exitInitializationMode()
    rerun = steps(ctl, plant, cu, pu, 0, N1 + N2)

    for fmu in (ctl, plant, ctl2, plant2):
        fmu.terminate()
        fmu.freeInstance()
    cu.close()
    pu.close()
    emit({
        "steps_before": N1,
        "steps_after": N2,
        "state_bytes": len(blobs[0]),
        "phi_hat_mid": phi_mid,
        "phi_hat_restored": phi_restored,
        "phi_hat_end": phi_end,
        "phi_hat_after_reset": phi_after_reset,
        "restored_first_difference": first_difference(reference, restored),
        "rerun_first_difference": first_difference(head + reference, rerun),
        "finite": all(math.isfinite(struct.unpack("<d", struct.pack("<Q", b))[0]) for r in reference for b in r),
    })


if __name__ == "__main__":
    main()
