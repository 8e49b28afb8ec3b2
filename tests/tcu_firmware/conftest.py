"""Fixtures of the TCU firmware tests: the toolchain checks (host gcc for the
SIL build and the probes; arm-none-eabi-gcc and qemu-system-arm for PIL,
installed by `make test` as in tests/target) and the shared host run."""
from __future__ import annotations

import os

import pytest

from clutch_ilc.tcu import firmware as fw


def _need(kind: str):
    missing = fw.missing_tools(kind)
    if missing:
        msg = f"{fw.INSTALL_HINT} (missing: {', '.join(missing)})"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(msg)
        pytest.skip(msg)


@pytest.fixture(scope="session")
def host_cc():
    _need("sil")


@pytest.fixture(scope="session")
def arm_toolchain():
    _need("pil")
