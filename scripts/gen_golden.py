#!/usr/bin/env python3
"""Regenerate the golden vectors of the fixed-point kernels (tests/golden/).

    .venv/bin/python scripts/gen_golden.py            # write tests/golden/*
    .venv/bin/python scripts/gen_golden.py --check    # exit 1 if any file would change

The generator lives in the test tree (tests/golden/generate.py), where the
golden tests import it; this is its command line.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests.golden.generate import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
