"""repro.machine: the CPU facts that run.json, `repro bench` and the golden test sets record."""

from pathlib import Path

import pytest

from repro.machine import cpuinfo


@pytest.mark.skipif("vendor_id" not in (Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""),
                    reason="an x86 /proc/cpuinfo")  # fmt: skip
def test_cpuinfo_reads_a_field_by_its_exact_name():
    """"model" is the model number, not the "model name" line; "cpu", a prefix of several fields, is none of them."""
    assert cpuinfo("model").isdigit() and not cpuinfo("model name").isdigit()
    assert cpuinfo("cpu family").isdigit() and cpuinfo("cpu") is None
