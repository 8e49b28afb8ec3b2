"""Fixtures of the TCU firmware tests: the toolchain checks (host gcc for the
SIL build and the probes; arm-none-eabi-gcc and qemu-system-arm for PIL,
installed by `make test` as in tests/target) and the shared host run."""
from __future__ import annotations

import pytest

from clutch_ilc.tcu import firmware as fw
from tests.conftest import require_tools


def _need(kind: str):
    require_tools(fw.missing_tools(kind), fw.INSTALL_HINT)


@pytest.fixture(scope="session")
def host_cc():
    _need("sil")


@pytest.fixture(scope="session")
def arm_toolchain():
    _need("pil")
