"""Which way the imports point (docs/architecture.md), checked two ways: on the
source (every `import`, `from ... import` and `cimport` line of each package)
and on what a fresh interpreter has loaded after importing a package.

    clutch_model   numpy/scipy and its own kernels
    ilc_core       clutch_model
    can_bridge     none of ours
    firmware_sim   clutch_model, can_bridge
    clutch_ilc     all of them (the only package that does)
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
OURS = ("clutch_model", "ilc_core", "can_bridge", "firmware_sim", "clutch_ilc")
ALLOWED = {
    "clutch_model": set(),
    "ilc_core": {"clutch_model"},
    "can_bridge": set(),
    "firmware_sim": {"clutch_model", "can_bridge"},
    "clutch_ilc": {"clutch_model", "ilc_core", "can_bridge", "firmware_sim"},
}
#: third-party packages a package may import (beyond the standard library)
THIRD_PARTY = {
    "clutch_model": {"numpy", "scipy", "cython", "libc"},
    "ilc_core": {"numpy", "scipy", "cython", "libc"},
}
IMPORT_LINE = re.compile(r"^\s*(?:from\s+([\w.]+)\s+(?:c?import)\b|c?import\s+([\w.]+(?:\s*,\s*[\w.]+)*))", re.M)


def _imported_roots(path: Path) -> set[str]:
    roots = set()
    for from_mod, mods in IMPORT_LINE.findall(path.read_text()):
        for mod in ([from_mod] if from_mod else [m.strip() for m in mods.split(",")]):
            roots.add(mod.split(".")[0])
    return roots


def _sources(pkg: str):
    return [p for p in (ROOT / pkg).rglob("*") if p.suffix in (".py", ".pyx", ".pxd")]


@pytest.mark.parametrize("pkg", OURS)
def test_source_imports_point_one_way(pkg):
    offenders = []
    for path in _sources(pkg):
        for root in _imported_roots(path) & set(OURS) - {pkg}:
            if root not in ALLOWED[pkg]:
                offenders.append(f"{path.relative_to(ROOT)} imports {root}")
    assert offenders == []


@pytest.mark.parametrize("pkg", sorted(THIRD_PARTY))
def test_the_numerics_import_only_numpy_scipy_and_the_standard_library(pkg):
    allowed = THIRD_PARTY[pkg] | set(sys.stdlib_module_names) | set(ALLOWED[pkg]) | {pkg}
    offenders = [f"{path.relative_to(ROOT)} imports {root}"
                 for path in _sources(pkg) for root in _imported_roots(path) - allowed]
    assert offenders == []


def test_the_import_check_sees_cimport_lines():
    # the regex itself, on the forms the packages use: a test of the test
    text = "from clutch_model._physics cimport ClutchModel\ncimport numpy\nimport a.b, c\nfrom x import (y,\n"
    found = set()
    for from_mod, mods in IMPORT_LINE.findall(text):
        found |= {m.split(".")[0] for m in ([from_mod] if from_mod else mods.split(","))}
    assert {m.strip() for m in found} == {"clutch_model", "numpy", "a", "c", "x"}


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    return {m.split(".")[0] for m in json.loads(out.stdout.splitlines()[-1])}


LOADS = {
    "clutch_model": "import clutch_model, clutch_model.nominal_sim, clutch_model._physics",
    "ilc_core": ("import ilc_core.observer.observer, ilc_core.laws.ilc, ilc_core.laws.norm_optimal, "
                 "ilc_core.laws.gain_design, ilc_core.fixed.fixedpoint, ilc_core.trajectory"),
    "can_bridge": "import can_bridge, can_bridge.clock, can_bridge.virtual, can_bridge.recorder, can_bridge.faults",
    "firmware_sim": "import firmware_sim.ecu_node, firmware_sim.plant, firmware_sim.reference_plant",
}


@pytest.mark.parametrize("pkg", sorted(LOADS))
def test_a_fresh_interpreter_loads_only_the_allowed_packages(pkg):
    loaded = _modules_after(LOADS[pkg]) & set(OURS)
    assert loaded - {pkg} <= ALLOWED[pkg], sorted(loaded - {pkg} - ALLOWED[pkg])


def test_the_controller_loads_no_bus():
    assert not {"can", "cantools"} & _modules_after(LOADS["ilc_core"])


def test_only_the_cli_opens_a_bus():
    opens = re.compile(r"\bcan\.Bus\(|\bcan\.interface\.Bus\(|VirtualBus\(")
    offenders = []
    for pkg in OURS:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).as_posix()
            if rel in ("clutch_ilc/commands/_bus.py", "clutch_ilc/benchmarks.py"):
                continue  # the CLI's bus opener; the benchmark's own bus pair
            for line in path.read_text().splitlines():
                code = line.split("#")[0]
                if opens.search(code) and "`" not in code and not code.lstrip().startswith(("class ", '"', "'")):
                    offenders.append(f"{rel}: {line.strip()}")
    assert offenders == []
