"""Facts about the machine a run or benchmark ran on, for run.json, `repro bench` and the golden test sets."""

from __future__ import annotations

import contextlib
import dataclasses
import platform
import re
import subprocess
from collections.abc import Callable
from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")  # Linux only; macOS and Windows have none
X86_MACHINES = frozenset({"x86_64", "amd64", "i386", "i686", "x86"})  # platform.machine(), lower case
UNKNOWN = "unknown"
# platform.processor() on Windows, e.g. "Intel64 Family 6 Model 158 Stepping 10, GenuineIntel"
_WINDOWS_PROCESSOR = re.compile(r"Family (?P<family>\d+) Model (?P<model>\d+).*, (?P<vendor>\w+)")


def cpuinfo(field: str, path: Path = CPUINFO) -> str | None:
    """A field of /proc/cpuinfo's first processor ("model name", "vendor_id", "model"), by its exact name; None where
    there is no such field or file."""
    with contextlib.suppress(OSError):
        for line in path.read_text().splitlines():
            name, _, value = line.partition(":")
            if name.strip() == field:
                return value.strip()
    return None


def is_x86(machine: str | None = None) -> bool:
    """Whether the machine (platform.machine() by default) is x86, where the AVX2/AVX-512 kernel choice exists."""
    return (platform.machine() if machine is None else machine).lower() in X86_MACHINES


@dataclasses.dataclass(frozen=True)
class Cpu:
    """Which CPU model, under which operating system: the smoke runs' floats depend on both (golden test sets)."""

    system: str  # platform.system(): Linux, Darwin, Windows
    vendor: str  # x86: vendor_id (AuthenticAMD, GenuineIntel); Linux arm64: arm_<CPU implementer>; macOS: Apple...
    family: str  # x86: cpu family; Linux arm64: CPU architecture
    model: str  # x86: model number; Linux arm64: CPU part; macOS: the brand string's chip (M2_Pro)
    name: str  # for people: "AMD EPYC", "Apple M2 Pro"

    @property
    def key(self) -> str:
        """The identity as one file-name-safe word, e.g. Linux-AuthenticAMD-23-1."""
        return "-".join(re.sub(r"[^A-Za-z0-9_.]+", "_", part).strip("_") or UNKNOWN
                        for part in (self.system, self.vendor, self.family, self.model))  # fmt: skip


def cpu(path: Path = CPUINFO, sysctl: Callable[[str], str | None] | None = None) -> Cpu:
    """This machine's CPU: from /proc/cpuinfo (`path`) where it has the fields (Linux x86 and arm64), else from
    `platform` (Windows' processor string names vendor, family and model) and, on macOS, `sysctl` (a reader of sysctl
    values; by default the sysctl command): the brand string (Apple M2 Pro) and the CPU family."""
    sysctl = sysctl or _sysctl
    system, machine, processor = platform.system() or UNKNOWN, platform.machine(), platform.processor()
    vendor, family, model = cpuinfo("vendor_id", path), cpuinfo("cpu family", path), cpuinfo("model", path)
    name = cpuinfo("model name", path)
    if vendor is None and (implementer := cpuinfo("CPU implementer", path)):  # Linux on ARM
        vendor = f"arm_{implementer}"
        family, model = cpuinfo("CPU architecture", path), cpuinfo("CPU part", path)
    if vendor is None and (parsed := _WINDOWS_PROCESSOR.search(processor)):
        vendor, family, model = parsed["vendor"], parsed["family"], parsed["model"]
    if vendor is None and system == "Darwin":
        brand = sysctl("machdep.cpu.brand_string")  # "Apple M2 Pro", "Intel(R) Core(TM) i7-9750H CPU @ 2.60GHz"
        name = name or brand
        vendor = sysctl("machdep.cpu.vendor") or (brand.split()[0] if brand else None)
        family = sysctl("machdep.cpu.family") or sysctl("hw.cpufamily")
        model = sysctl("machdep.cpu.model") or (" ".join(brand.split()[1:]) if brand else None)
    return Cpu(system=system, vendor=vendor or processor or machine or UNKNOWN, family=family or UNKNOWN,
               model=model or UNKNOWN, name=name or processor or machine or UNKNOWN)  # fmt: skip


def _sysctl(name: str) -> str | None:
    """A macOS sysctl value; None where there is no such name or no sysctl."""
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        done = subprocess.run(["sysctl", "-n", name], capture_output=True, text=True, timeout=10)
        if done.returncode == 0 and done.stdout.strip():
            return done.stdout.strip()
    return None
