"""repro.machine: the CPU facts that run.json, `repro bench` and the golden test sets record."""

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

from repro.machine import CPUINFO, cpu, cpuinfo, is_x86

REPO = Path(__file__).resolve().parents[1]
X86_CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
cpu family\t: 23
model\t\t: 1
model name\t: AMD EPYC
stepping\t: 2

processor\t: 1
vendor_id\t: AuthenticAMD
"""
ARM64_CPUINFO = """processor\t: 0
BogoMIPS\t: 243.75
Features\t: fp asimd evtstrm aes pmull sha1 sha2 crc32 atomics fphp asimdhp cpuid asimdrdm lrcpc dcpop asimddp
CPU implementer\t: 0x41
CPU architecture: 8
CPU variant\t: 0x3
CPU part\t: 0xd0c
CPU revision\t: 1
"""
NO_SYSCTL = {}.get  # a sysctl that has no value at all
PIN_NAMES = ("ATEN_CPU_CAPABILITY", "MKL_CBWR", "DNNL_MAX_CPU_ISA", "NPY_DISABLE_CPU_FEATURES")  # tests/conftest.py


def on(monkeypatch, system, machine, processor):
    """platform reports another operating system and processor (only these three facts change)."""
    monkeypatch.setattr(platform, "system", lambda: system)
    monkeypatch.setattr(platform, "machine", lambda: machine)
    monkeypatch.setattr(platform, "processor", lambda: processor)


@pytest.mark.skipif("vendor_id" not in (CPUINFO.read_text() if CPUINFO.exists() else ""), reason="an x86 /proc/cpuinfo")
def test_cpuinfo_reads_a_field_by_its_exact_name():
    """"model" is the model number, not the "model name" line; "cpu", a prefix of several fields, is none of them."""
    assert cpuinfo("model").isdigit() and not cpuinfo("model name").isdigit()
    assert cpuinfo("cpu family").isdigit() and cpuinfo("cpu") is None
    here = cpu()
    assert here.key == f"{platform.system()}-{cpuinfo('vendor_id')}-{cpuinfo('cpu family')}-{cpuinfo('model')}"


def test_an_x86_linux_cpu_is_its_vendor_family_and_model(tmp_path, monkeypatch):
    """On x86 Linux the identity is vendor_id, cpu family and model of the first processor (23-1: the AMD EPYC VM)."""
    (tmp_path / "cpuinfo").write_text(X86_CPUINFO)
    on(monkeypatch, "Linux", "x86_64", "")
    found = cpu(tmp_path / "cpuinfo", sysctl=NO_SYSCTL)
    assert (found.vendor, found.family, found.model, found.name) == ("AuthenticAMD", "23", "1", "AMD EPYC")
    assert found.key == "Linux-AuthenticAMD-23-1"


def test_an_arm64_linux_cpu_is_its_implementer_architecture_and_part(tmp_path, monkeypatch):
    """Linux on arm64 has no vendor_id: the identity is the CPU implementer, architecture and part (0xd0c: Neoverse
    N1), and the pins and their tests, x86 ISA names, do not apply."""
    (tmp_path / "cpuinfo").write_text(ARM64_CPUINFO)
    on(monkeypatch, "Linux", "aarch64", "")
    assert cpu(tmp_path / "cpuinfo", sysctl=NO_SYSCTL).key == "Linux-arm_0x41-8-0xd0c"
    assert not is_x86()


def test_with_no_cpuinfo_macos_is_read_from_sysctl_and_platform(tmp_path, monkeypatch):
    """Where /proc/cpuinfo is missing (macOS), the brand string names the chip: two Apple chips are two CPUs; with no
    sysctl either, platform's processor and machine still give a key."""
    missing = tmp_path / "no-cpuinfo"
    on(monkeypatch, "Darwin", "arm64", "arm")
    values = {"machdep.cpu.brand_string": "Apple M2 Pro", "hw.cpufamily": "3660830781"}
    apple = cpu(missing, sysctl=values.get)
    assert apple.key == "Darwin-Apple-3660830781-M2_Pro" and apple.name == "Apple M2 Pro"
    m1 = cpu(missing, sysctl={**values, "machdep.cpu.brand_string": "Apple M1"}.get)
    assert m1.key != apple.key
    assert cpu(missing, sysctl=NO_SYSCTL).key == "Darwin-arm-unknown-unknown"
    on(monkeypatch, "Darwin", "x86_64", "i386")  # an Intel Mac: sysctl has the x86 fields
    intel = {"machdep.cpu.vendor": "GenuineIntel", "machdep.cpu.family": "6", "machdep.cpu.model": "158",
             "machdep.cpu.brand_string": "Intel(R) Core(TM) i7-9750H CPU @ 2.60GHz"}  # fmt: skip
    assert cpu(missing, sysctl=intel.get).key == "Darwin-GenuineIntel-6-158"


def test_with_no_cpuinfo_windows_is_read_from_the_processor_string(tmp_path, monkeypatch):
    """Windows' platform.processor() names vendor, family and model, as /proc/cpuinfo does."""
    on(monkeypatch, "Windows", "AMD64", "Intel64 Family 6 Model 158 Stepping 10, GenuineIntel")
    assert cpu(tmp_path / "no-cpuinfo", sysctl=NO_SYSCTL).key == "Windows-GenuineIntel-6-158"
    assert is_x86()


def test_is_x86_by_platform_machine():
    """x86 is x86_64, AMD64 (Windows), i386 and i686; arm64 and aarch64 are not."""
    assert all(is_x86(m) for m in ("x86_64", "AMD64", "i386", "i686"))
    assert not any(is_x86(m) for m in ("arm64", "aarch64", "ppc64le", ""))


@pytest.mark.parametrize("machine, pinned", [("x86_64", True), ("arm64", False)])
def test_the_kernel_pins_apply_on_x86_only(machine, pinned):
    """tests/conftest.py sets the AVX2 pins on an x86 machine and none elsewhere (they are x86 ISA names)."""
    code = (f"import json, os, platform, runpy; platform.machine = lambda: {machine!r}; "
            "pins = sorted(runpy.run_path('tests/conftest.py')['KERNEL_PINS']); "
            "print(json.dumps([pins, [name for name in pins if name in os.environ]]))")  # fmt: skip
    unpinned = {name: value for name, value in os.environ.items() if name not in PIN_NAMES}
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=unpinned, capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    pins, set_here = json.loads(out.stdout.splitlines()[-1])
    assert pins == sorted(PIN_NAMES) and set_here == (pins if pinned else [])
