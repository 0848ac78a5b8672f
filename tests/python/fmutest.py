"""Shared helpers of the fmpy end-to-end scripts: where the FMUs are, their variables, the exact
zero-order-hold solution of the Duhem model (eq. 7) and the paper's error metrics (eqs. 41-43).

Only the standard library, fmpy and numpy: the reference solution here is independent of the Rust code.
"""
import json
import math
import os
import sys

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
FMU_DIR = os.environ.get("PIEZO_FMU_DIR") or os.path.join(
    os.environ.get("CARGO_TARGET_DIR") or os.path.join(ROOT, "target"), "fmu")
RANGE_UM = 36.0  # stroke of the paper's stage: MAX % = max|e| / 36 um (docs/design.md, "MAX % and the metric window")


def fmu_path(name):
    path = os.path.join(FMU_DIR, name + ".fmu")
    if not os.path.isfile(path):
        sys.exit(f"{path} is missing: run `bash scripts/setup.sh` and "
                 f"`cargo run --release -p harness -- package` first")
    return path


def emit(obj):
    """One JSON document on stdout (what the Rust tests parse)."""
    json.dump(obj, sys.stdout, allow_nan=True)
    sys.stdout.write("\n")


def variables(model_description):
    return {v.name: v for v in model_description.modelVariables}


def start_values(model_description):
    """Start values of the Real parameters, by name (the FMU's nominal defaults)."""
    return {v.name: float(v.start) for v in model_description.modelVariables
            if v.causality == "parameter" and v.type == "Real" and v.start is not None}


class Duhem:
    """Eq. 7 with polynomial f, g (eq. 6) under a zero-order-hold input, computed the slow, obvious way:
    across each input jump h follows dh/du = s alpha (f(u) - h) + g(u) (s = sign of the jump), integrated
    by RK4 in u with steps of at most du_max; over the step x advances exactly with u and h held:
    x(t+T) = e^(a0 T) x + (e^(a0 T) - 1)/a0 (a1 u + a2 h)."""

    def __init__(self, p, du_max=2e-3):
        self.a0, self.a1, self.a2, self.alpha = p["a0"], p["a1"], p["a2"], p["alpha"]
        self.f = [p[f"f{i}"] for i in range(8)]
        self.g = [p[f"g{i}"] for i in range(8)]
        self.du_max = du_max

    @staticmethod
    def _poly(c, u):
        acc = 0.0
        for a in reversed(c):
            acc = acc * u + a
        return acc

    def jump(self, u0, u1, h):
        if u1 == u0:
            return h
        s = 1.0 if u1 > u0 else -1.0
        n = max(4, math.ceil(abs(u1 - u0) / self.du_max))
        du = (u1 - u0) / n

        def rhs(u, h):
            return s * self.alpha * (self._poly(self.f, u) - h) + self._poly(self.g, u)

        u = u0
        for _ in range(n):
            k1 = rhs(u, h)
            k2 = rhs(u + du / 2, h + du / 2 * k1)
            k3 = rhs(u + du / 2, h + du / 2 * k2)
            k4 = rhs(u + du, h + du * k3)
            h += du / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            u += du
        return h

    def simulate(self, us, T, x=0.0, h=0.0, u_prev=0.0):
        """x, h at t_0 .. t_n for u[k] held over [t_k, t_k+1): lists of len(us) + 1."""
        e = math.exp(self.a0 * T)
        c = math.expm1(self.a0 * T) / self.a0
        xs, hs = [x], [h]
        for u in us:
            h = self.jump(u_prev, u, h)
            u_prev = u
            x = e * x + c * (self.a1 * u + self.a2 * h)
            xs.append(x)
            hs.append(h)
        return xs, hs


def metrics(err):
    """RMS (eq. 41), MAX (eq. 42, in um and in % of the 36 um range), MA (eq. 43)."""
    n = len(err)
    if n == 0:
        return {"rms_um": float("nan"), "max_um": float("nan"), "max_pct": float("nan"), "ma_um": float("nan")}
    sq = ab = mx = 0.0
    for e in err:  # plain sequential sums (Python's sum() compensates; the Rust side does not)
        sq += e * e
        ab += abs(e)
        mx = max(mx, abs(e))
    return {"rms_um": math.sqrt(sq / n), "max_um": mx, "max_pct": 100.0 * mx / RANGE_UM, "ma_um": ab / n}
