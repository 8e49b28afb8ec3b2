#!/usr/bin/env python3
"""Regenerate the golden vectors of the fixed-point kernels (tests/golden/).

    .venv/bin/python scripts/gen_golden.py            # write tests/golden/*
    .venv/bin/python scripts/gen_golden.py --check    # exit 1 if any file would change

Deterministic: integer inputs come from `random.Random(SEED).getrandbits`
(stable across Python versions), physical inputs from the nominal model,
the observer design and one benchmark-plant trial with a fixed noise seed.
tests/ilc_core/test_golden.py compares the kernels with these files bit for bit and
checks that this script reproduces them byte for byte.

Files:
  primitives.txt        one primitive call per line: name args... result
  model_tables.npy      (7, n) int32: h, dh, P_f, T_sd supply/exhaust, T_g supply/exhaust
  constants.txt         name value: model scalars, observer, filter and law constants
  observer_gain.npy     (2, M, 2) int32: gain mantissas, exponents
  observer_io.npy       (N, 4) int32: u Q16, y Q16, x1_hat Q39, x2_hat Q39 (row = tick)
  flow.npy              (K, 7) int32: x1, x2, v, P_p, dv/dx2, h, L_g L_f h
  ilc_inputs.npy        (10, N) int32: u, y Q20, x1, x2, y_d, y_d', y_d'', z_d, z_d', z_d''
  ilc_gains.npy         (6, N) int32: proposed-law gain mantissas
  ilc_outputs.npy       (3, N) int32: proposed u, conventional u (Q16), s2(t)
"""
from __future__ import annotations

import argparse
import io
import random
import sys
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).resolve().parent
SEED = 20261213
N = 400
TS = 1e-3
CUTOFF_HZ = 50.0
S2_CAP = 1e-4

I32 = (-(2**31), 2**31 - 1)


def _npy(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a, dtype=np.int32), allow_pickle=False)
    return buf.getvalue()


def _edge32():
    return [0, 1, -1, 2, -2, I32[1], I32[0], I32[1] - 1, I32[0] + 1, 2**30, -(2**30), 2**15, -(2**15)]


def primitive_cases() -> list[tuple]:
    """(name, args) of every primitive call in primitives.txt."""
    rnd = random.Random(SEED)

    def r32():
        return rnd.getrandbits(32) - 2**31

    def r64():
        return rnd.getrandbits(64) - 2**63

    cases: list[tuple] = []
    edge = _edge32()
    for a in edge:
        for b in edge:
            cases += [("add_sat", (a, b)), ("sub_sat", (a, b)), ("mul_q", (a, b, 31)), ("div_q", (a, b, 16))]
    for _ in range(64):
        a, b = r32(), r32()
        s = rnd.getrandbits(6) % 63
        cases += [("add_sat", (a, b)), ("sub_sat", (a, b)), ("mul_q", (a, b, s)),
                  ("div_q", (a, b, s % 32)), ("lshift_sat", (a, s % 32)), ("sqrt_q", (a, s % 32))]
        x = r64()
        cases += [("rshift_round", (x, s)), ("sat32", (x,)), ("isqrt64_round", (x + 2**63,))]
    for s in (0, 1, 30, 31):
        for a in edge:
            cases += [("lshift_sat", (a, s)), ("rshift_round", (a, s)), ("sqrt_q", (a, s))]
    table = [r32() >> 4 for _ in range(9)]
    for _ in range(48):
        x = (rnd.getrandbits(12) - 512)
        cases.append(("lut1", (tuple(table), x, -100, 7)))
    grid = tuple(tuple(r32() >> 3 for _ in range(4)) for _ in range(3))
    for _ in range(48):
        cases.append(("lut2", (grid, rnd.getrandbits(9) - 64, rnd.getrandbits(10) - 64, 0, 6, -16, 7)))
    return cases


def eval_primitive(fx, name: str, args: tuple) -> int:
    fn = getattr(fx, "py_" + name)
    if name == "lut1":
        table, x, x0, s = args
        return fn(np.array(table, np.int32), x, x0, s)
    if name == "lut2":
        grid, x1, x2, x1_0, s1, x2_0, s2 = args
        return fn(np.array(grid, np.int32), x1, x2, x1_0, s1, x2_0, s2)
    return fn(*args)


def _fmt_args(args) -> str:
    out = []
    for a in args:
        if isinstance(a, tuple):
            flat = np.array(a).ravel().tolist()
            out.append("[" + ",".join(str(v) for v in flat) + "]")
        else:
            out.append(str(a))
    return " ".join(out)


def primitives_text(fx) -> str:
    lines = ["# name args... result   (ilc_core.fixed._fixed, round half up, saturating)"]
    for name, args in primitive_cases():
        lines.append(f"{name} {_fmt_args(args)} {eval_primitive(fx, name, args)}")
    return "\n".join(lines) + "\n"


def design():
    """Everything the kernel golden vectors are made from (float design, then quantised)."""
    from firmware_sim.plant import BenchmarkPlant
    from firmware_sim.settings import PlantSettings
    from ilc_core.fixed import fixedpoint as fp
    from ilc_core.laws import ilc
    from clutch_model.model import ClutchModel
    from ilc_core.observer.observer import Observer, ObserverSettings, design_observer_gains
    from clutch_model.params import NOMINAL
    from ilc_core.reference import build_reference
    from ilc_core.fixed.tables import quantize
    from ilc_core.trajectory import desired_trajectory

    model = ClutchModel(NOMINAL)
    ref = build_reference(model, N, TS)
    # settings and gains pinned here, not taken from defaults, so a retuned
    # default elsewhere does not silently change the golden vectors
    gains = design_observer_gains(NOMINAL, ref, TS, 1.0, ObserverSettings(
        q_piston=1.0e-6, q_spool=3.0e-5, table_points=256, substeps=4, spool_floor=1.0e-5))
    desired = desired_trajectory(model, ref)
    u = np.clip(desired.u, 0.0, 1200.0)
    rec = BenchmarkPlant(NOMINAL, PlantSettings(), Ts=TS, sigma_w=1.0, truncate_sigmas=3.0,
                         seed=SEED).run_trial(u)
    y = np.asarray(rec.torque_meas)
    qobs = fp.QObserver(NOMINAL, gains, TS, gains.substeps)
    # the paper §3.1 gains of the nominal design (G0y, G1y, G2x), plus G0x, G1x
    G = ilc.ProposedGains(G0y=6.0656e-05, G1y=1.9767e-07, G2x=33.602, G0x=2.0e3, G1x=5.0).as_array(N)
    x_hat_f = Observer(NOMINAL, gains, TS, kernel="q").run(u, y)
    return dict(fp=fp, quantize=quantize, params=NOMINAL, ref=ref, gains=gains, u=u, y=y,
                qobs=qobs, G=G, x_hat=x_hat_f)


def kernel_files() -> dict[str, bytes]:
    d = design()
    fp, quantize, qobs = d["fp"], d["quantize"], d["qobs"]
    tab = qobs.tables
    files: dict[str, bytes] = {}
    files["model_tables.npy"] = _npy(np.vstack([tab.h, tab.dh, tab.P_f, tab.T_sd, tab.T_g]))
    files["observer_gain.npy"] = _npy(np.stack([qobs.mant, qobs.expo]))
    idx_scale, idx_q = fp.coefficient((d["gains"].points - 1) / d["gains"].x1_max)
    hstep = int(quantize(TS / qobs.substeps, "t"))
    coef = fp.qfilter_coefficients(CUTOFF_HZ, TS)
    deriv = fp.deriv_constants(TS)
    # observer: integer in, integer out
    uq = quantize(d["u"], "u")
    yq16 = quantize(d["y"], "h")
    qobs._k.reset(0, 0)
    xq = qobs.run_q(uq, yq16)
    files["observer_io.npy"] = _npy(np.column_stack([uq, yq16, xq]))
    # model kernels on a grid that crosses both branches, the contact and the clamps
    x1 = np.concatenate([np.linspace(0, 1.62e-3, 28), [2.08e-3, 2.5e-3, -1e-5]])
    x2 = np.concatenate([np.linspace(-0.5e-3, 0.5e-3, 13), [0.0, 1e-9, -1e-9, 3e-3]])
    X1, X2 = (a.ravel() for a in np.meshgrid(x1, x2, indexing="ij"))
    q1, q2 = quantize(X1, "x1"), quantize(X2, "x2")
    raw = np.empty((5, q1.shape[0]), np.int32)
    fp._k.QTables(tab).flow(q1, q2, raw)
    files["flow.npy"] = _npy(np.column_stack([q1, q2, raw.T]))
    # learning updates
    n, u_l, y_l, x_l, yr = fp._law_inputs(d["u"], d["y"], d["x_hat"], d["ref"].y_derivs())
    zr = np.vstack([quantize(d["ref"].x_derivs()[j], fp.Z_REF_Q[j]) for j in range(3)])
    Gm, Gsh = fp.quantize_gain_rows(d["G"])
    files["ilc_inputs.npy"] = _npy(np.vstack([u_l, y_l, x_l.T, yr, zr]))
    files["ilc_gains.npy"] = _npy(Gm)
    q_s2 = min(fp.block_exponent(S2_CAP), 54)
    cap = int(quantize(S2_CAP, q_s2))
    s0m, s0q = fp.coefficient(0.0)
    outs = []
    qt = fp._k.QTables(tab)
    work, sig, out = fp._buffers(n)
    qt.proposed(u_l, y_l, x_l, yr, zr, Gm, Gsh, coef, deriv, 0, 1200 << 16, work, sig, out)
    outs.append(out.copy())
    qt.conventional(u_l, y_l, x_l, yr, s0m, s0q + 4, s0m, s0q - 8, cap, q_s2, coef, deriv, 0, 1200 << 16,
                    work, sig, out)
    outs += [out.copy(), sig[3].copy()]
    files["ilc_outputs.npy"] = _npy(np.vstack(outs))
    const = {
        "shift": tab.shift, "P_s": tab.P_s, "P_t": tab.P_t, "a22": tab.a22, "bP": tab.bP, "c0": tab.c0,
        "g": tab.g, "idx_scale": idx_scale, "idx_q": idx_q, "hstep": hstep, "x1_max": qobs.x1_max_q,
        "x2_max": qobs.x2_max_q, "substeps": qobs.substeps,
        "coef": ",".join(str(int(c)) for c in coef),
        "deriv": ",".join(f"{m}:{q}" for m, q in deriv),
        "G_sh": ",".join(str(int(s)) for s in Gsh), "s2_cap": cap, "q_s2": q_s2,
        "s01": f"{s0m}:{s0q + 4}:{s0m}:{s0q - 8}",
    }
    files["constants.txt"] = ("".join(f"{k} {v}\n" for k, v in const.items())).encode()
    return files


def build() -> dict[str, bytes]:
    """All golden files, name -> exact bytes."""
    from ilc_core.fixed import _fixed as fx

    files = {"primitives.txt": primitives_text(fx).encode()}
    files.update(kernel_files())
    return files


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare instead of writing")
    args = ap.parse_args(argv)
    files = build()
    if args.check:
        stale = [n for n, b in files.items() if not (GOLDEN / n).exists() or (GOLDEN / n).read_bytes() != b]
        for n in stale:
            print(f"golden file differs: tests/golden/{n}", file=sys.stderr)
        return 1 if stale else 0
    GOLDEN.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (GOLDEN / name).write_bytes(data)
    print(f"wrote {len(files)} files to {GOLDEN.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
