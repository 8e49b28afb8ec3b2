"""Which way the imports point (README "Layout"): the ECU side knows nothing of
the TCU's observer, laws or learning loop; the controller knows no bus; only
the CLI opens a bus."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[1]
#: the shared physics the simulated ECU and the TCU both use (ilc_core's model layer)
SHARED_PHYSICS = {"ilc_core", "ilc_core.errors", "ilc_core.params", "ilc_core.model", "ilc_core._physics"}


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True, cwd=ROOT)
    return set(json.loads(out.stdout.splitlines()[-1]))


def test_the_ecu_side_imports_only_the_shared_physics_of_ilc_core():
    mods = _modules_after("import firmware_sim.ecu_node, firmware_sim.plant, firmware_sim.reference_plant")
    ours = {m for m in mods if m.split(".")[0] in ("ilc_core", "clutch_ilc")}
    assert ours <= SHARED_PHYSICS, sorted(ours - SHARED_PHYSICS)
    assert "can_bridge" in mods  # it does speak the bus


def test_the_controller_imports_no_bus():
    mods = _modules_after("import ilc_core.observer, ilc_core.ilc, ilc_core.gain_design, ilc_core.fixedpoint")
    assert not {"can", "cantools", "can_bridge", "firmware_sim"} & {m.split(".")[0] for m in mods}


def test_can_bridge_imports_no_controller_and_no_ecu():
    mods = _modules_after("import can_bridge, can_bridge.clock, can_bridge.virtual, can_bridge.recorder")
    assert not {"ilc_core", "firmware_sim", "clutch_ilc"} & {m.split(".")[0] for m in mods}


def test_only_the_cli_opens_a_bus():
    opens = re.compile(r"\bcan\.Bus\(|\bcan\.interface\.Bus\(|VirtualBus\(")
    offenders = []
    for pkg in ("ilc_core", "firmware_sim", "can_bridge", "clutch_ilc"):
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).as_posix()
            if rel in ("clutch_ilc/commands/_bus.py", "clutch_ilc/benchmarks.py"):
                continue  # the CLI's bus opener; the benchmark's own bus pair
            for line in path.read_text().splitlines():
                code = line.split("#")[0]
                if opens.search(code) and "`" not in code and not code.lstrip().startswith(("class ", '"', "'")):
                    offenders.append(f"{rel}: {line.strip()}")
    assert offenders == []
