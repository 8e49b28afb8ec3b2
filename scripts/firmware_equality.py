#!/usr/bin/env python3
"""The TCU firmware (SIL or PIL) against the Python TCU running the same arithmetic
(`--kernel q`; norm-optimal and robust-norm-optimal `--kernel target`) over the virtual bus, one JSON line per
law: applied currents of every tick and the metrics bit for bit, the ECU's bad frames,
ticks/s and, in PIL, the instruction counts, stack and image size (the helpers are
tests/tcu_firmware/runs.py, which the tests use).

    .venv/bin/python scripts/firmware_equality.py --tcu sil --iterations 20
    .venv/bin/python scripts/firmware_equality.py --tcu pil --iterations 20 --method norm-optimal
    .venv/bin/python scripts/firmware_equality.py --tcu pil --iterations 20 --method robust-norm-optimal
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.tcu_firmware.runs import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
