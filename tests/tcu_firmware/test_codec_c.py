"""The firmware's frame codec is generated from dbc/clutch.dbc (cantools
generate_c_source): the committed copy equals a fresh generation, and it
compiles cleanly for the host and the Cortex-M4F with the project's flags."""
from __future__ import annotations

import subprocess

from clutch_ilc import bench_target as bt
from clutch_ilc.tcu import firmware as fw


def test_committed_codec_equals_a_fresh_generation():
    assert fw.codec_differences() == []


def test_a_changed_dbc_would_be_seen(tmp_path):
    """The comparison is not vacuous: a generated file with one layout line
    changed differs from the fresh one."""
    fresh = fw.generate_codec(tmp_path)
    text = (tmp_path / "clutch.h").read_text()
    assert fw._strip_stamp(text) == fw._strip_stamp((fw.GENERATED / "clutch.h").read_text())
    changed = text.replace("#define CLUTCH_ECU_CLUTCH_MEAS_FRAME_ID (0x110u)", "#define CLUTCH_ECU_CLUTCH_MEAS_FRAME_ID (0x112u)")
    assert changed != text and fw._strip_stamp(changed) != fw._strip_stamp(text)
    assert [p.name for p in fresh] == ["clutch.c", "clutch.h", "clutch_e2e.h"]
    assert "#define TCU_E2E_ID_MEAS (0xC110u)" in (tmp_path / "clutch_e2e.h").read_text()


def test_codec_compiles_for_host_and_target(host_cc, arm_toolchain, tmp_path):
    src = fw.GENERATED / "clutch.c"
    subprocess.run(["gcc", *bt.WARN, "-O2", "-c", str(src), "-o", str(tmp_path / "h.o")], check=True)
    subprocess.run(["arm-none-eabi-gcc", *bt.ARM_FLAGS, "-Os", f"-I{fw.MPS2 / 'include'}", "-c", str(src),
                    "-o", str(tmp_path / "t.o")], check=True)
