"""Golden vectors of the fixed-point kernels (tests/golden/, written by
tests/golden/generate.py, scripts/gen_golden.py): the kernels reproduce the committed outputs bit for
bit from the committed inputs, and the script reproduces every file byte
for byte."""
from tests.golden import generate
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from ilc_core.fixed import _fixed as fx
from ilc_core.fixed import _fixed_kernels as K

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "golden"


def _load_script():
    return generate


def _constants() -> dict:
    out = {}
    for line in (GOLDEN / "constants.txt").read_text().splitlines():
        k, v = line.split(" ", 1)
        out[k] = v
    return out


def _ints(s: str) -> list[int]:
    return [int(v) for v in s.split(",")]


def _parse_arg(tok: str):
    if tok.startswith("["):
        return [int(v) for v in tok[1:-1].split(",")]
    return int(tok)


def test_primitives_match_golden():
    n = 0
    for line in (GOLDEN / "primitives.txt").read_text().splitlines():
        if line.startswith("#"):
            continue
        name, *toks = line.split()
        args = [_parse_arg(t) for t in toks[:-1]]
        want = int(toks[-1])
        if name == "lut1":
            got = fx.py_lut1(np.array(args[0], np.int32), *args[1:])
        elif name == "lut2":
            got = fx.py_lut2(np.array(args[0], np.int32).reshape(3, 4), *args[1:])
        else:
            got = getattr(fx, "py_" + name)(*args)
        assert got == want, line
        n += 1
    assert n > 1000


@pytest.fixture(scope="module")
def golden_tables():
    c = _constants()
    t = np.load(GOLDEN / "model_tables.npy")
    tab = SimpleNamespace(h=t[0], dh=t[1], P_f=t[2], T_sd=t[3:5], T_g=t[5:7], shift=int(c["shift"]),
                          **{k: int(c[k]) for k in ("P_s", "P_t", "a22", "bP", "c0", "g")})
    return c, K.QTables(tab)


def test_observer_matches_golden(golden_tables):
    c, qt = golden_tables
    mant, expo = np.load(GOLDEN / "observer_gain.npy")
    io = np.load(GOLDEN / "observer_io.npy")
    k = K.QObserverKernel(qt, mant, expo, int(c["idx_scale"]), int(c["idx_q"]), int(c["hstep"]),
                          int(c["x1_max"]), int(c["x2_max"]), int(c["substeps"]))
    out = np.empty((io.shape[0], 2), np.int32)
    k.run(np.ascontiguousarray(io[:, 0]), np.ascontiguousarray(io[:, 1]), out)
    np.testing.assert_array_equal(out, io[:, 2:])


def test_flow_matches_golden(golden_tables):
    _, qt = golden_tables
    g = np.load(GOLDEN / "flow.npy")
    raw = np.empty((5, g.shape[0]), np.int32)
    qt.flow(np.ascontiguousarray(g[:, 0]), np.ascontiguousarray(g[:, 1]), raw)
    np.testing.assert_array_equal(raw.T, g[:, 2:])


def test_learning_updates_match_golden(golden_tables):
    c, qt = golden_tables
    inp = np.load(GOLDEN / "ilc_inputs.npy")
    Gm = np.load(GOLDEN / "ilc_gains.npy")
    want = np.load(GOLDEN / "ilc_outputs.npy")
    n = inp.shape[1]
    u, y = np.ascontiguousarray(inp[0]), np.ascontiguousarray(inp[1])
    x = np.ascontiguousarray(inp[2:4].T)
    yr, zr = np.ascontiguousarray(inp[4:7]), np.ascontiguousarray(inp[7:10])
    coef = np.array(_ints(c["coef"]), np.int32)
    deriv = tuple(tuple(int(v) for v in p.split(":")) for p in c["deriv"].split(","))
    G_sh = np.array(_ints(c["G_sh"]), np.intc)
    work, sig, out = np.empty(n + 18, np.int32), np.empty((6, n), np.int32), np.empty(n, np.int32)
    qt.proposed(u, y, x, yr, zr, Gm, G_sh, coef, deriv, 0, 1200 << 16, work, sig, out)
    np.testing.assert_array_equal(out, want[0])
    s0m, s0sh, s1m, s1sh = (int(v) for v in c["s01"].split(":"))
    qt.conventional(u, y, x, yr, s0m, s0sh, s1m, s1sh, int(c["s2_cap"]), int(c["q_s2"]), coef, deriv,
                    0, 1200 << 16, work, sig, out)
    np.testing.assert_array_equal(out, want[1])
    np.testing.assert_array_equal(sig[3], want[2])


def test_script_reproduces_committed_files():
    files = _load_script().build()
    committed = sorted(p.name for p in GOLDEN.iterdir() if p.suffix in (".txt", ".npy"))
    assert sorted(files) == committed
    for name, data in files.items():
        assert (GOLDEN / name).read_bytes() == data, f"tests/golden/{name} is stale: run scripts/gen_golden.py"
