"""Pins the CPU kernels of torch, MKL, oneDNN and numpy to AVX2 for the whole suite on x86, before either is imported.

Each library picks its kernels by the CPU (AVX2 or AVX-512), and their float rounding differs; training amplifies the
difference. Pinned, every x86-64 CPU with AVX2 runs the AVX2 kernels, yet the smoke runs' CSVs still differ between
CPU models, so the golden sets (tests/experiments/golden, docs/testing.md) are per CPU model. The pins are x86 ISA
names: elsewhere (arm64) they are not set. Users' runs are not pinned.
"""

import json
import os
import subprocess
import sys

KERNEL_PINS = {
    "ATEN_CPU_CAPABILITY": "avx2",  # torch's own kernels
    "MKL_CBWR": "AVX2",  # MKL's conditional numerical reproducibility: the AVX2 code path on any newer CPU
    "DNNL_MAX_CPU_ISA": "AVX2",  # oneDNN (torch's mkldnn)
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # numpy's AVX-512 dispatch targets
}

_too_late = sorted({"numpy", "torch"} & set(sys.modules))
if _too_late:
    raise RuntimeError(f"{', '.join(_too_late)} imported before tests/conftest.py could pin the CPU kernels")

from repro.machine import is_x86  # noqa: E402  (imports neither numpy nor torch: tests/test_layers.py)

if is_x86():
    os.environ.update(KERNEL_PINS)

import pytest  # noqa: E402  (after the pins: pytest's plugins may import numpy)

GOLDEN_PROPERTY = "golden"  # a test's user property: the line saying which golden set its CSVs were compared with
_golden_lines: set[str] = set()


@pytest.fixture
def modules_loaded_by():
    """Imports modules in a fresh interpreter and returns every module that import loaded (the suite's own
    process has imported everything, so an import-light check needs a new one)."""

    def loaded(*modules: str) -> set[str]:
        code = f"import json, sys, {', '.join(modules)}; print(json.dumps(sorted(sys.modules)))"
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        return set(json.loads(done.stdout))

    return loaded


def pytest_addoption(parser):
    parser.addoption("--regenerate-golden", action="store_true",
                     help="write the smoke runs' CSVs as tests/experiments/golden (`make golden`), for a change "
                     "meant to change results")  # fmt: skip


def pytest_runtest_logreport(report):
    """Collects the golden-set lines the tests recorded (from xdist's workers too: user properties travel)."""
    for name, line in report.user_properties:
        if name == GOLDEN_PROPERTY:
            _golden_lines.add(line)


def pytest_terminal_summary(terminalreporter):
    """One line at the end of the run: the golden set the smoke CSVs were compared with, or that this CPU has none."""
    for line in sorted(_golden_lines):
        terminalreporter.write_line(line)
