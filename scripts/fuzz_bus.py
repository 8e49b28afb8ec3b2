#!/usr/bin/env python3
"""Fuzz both bus nodes with random and mutated frames (the harness is
tests/system/fuzz_harness.py, imported by tests/system/test_fuzz.py).

    .venv/bin/python scripts/fuzz_bus.py --frames 1000000 --seed 1            # every part
    .venv/bin/python scripts/fuzz_bus.py --frames 200000 --part ecu --seed 5
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.system.fuzz_harness import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
