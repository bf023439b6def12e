"""The GPU check's carried wheels: the list, the lock `make gpu-wheels` records, and the GPU machine's packages.

The wheels are cp312 (the GPU machine's Python), so they cannot be installed here; their own metadata, recorded
in tools/gpu_wheels.lock.json, is checked instead: every requirement is carried or already on the machine.
"""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[2]
TOOLS = ROOT / "tools"
# The GPU machine's interpreter and platform, for the requirements' environment markers.
GPU_ENVIRONMENT = {
    "python_version": "3.12",
    "python_full_version": "3.12.3",
    "platform_system": "Linux",
    "platform_machine": "x86_64",
    "sys_platform": "linux",
    "os_name": "posix",
    "implementation_name": "cpython",
    "platform_python_implementation": "CPython",
    "extra": "",
}
LIMIT_BYTES = 60 << 20


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _pins(path: Path) -> dict[str, str | None]:
    """``name -> version`` (``None`` where the file gives no version) of a list file, comments dropped."""
    pins: dict[str, str | None] = {}
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            pins[_norm(name)] = version or None
    return pins


def machine_packages() -> dict[str, str | None]:
    return _pins(TOOLS / "gpu_machine_packages.txt")


def carried_packages() -> dict[str, str | None]:
    return _pins(TOOLS / "gpu_wheels.txt")


def _lock() -> dict:
    return json.loads((TOOLS / "gpu_wheels.lock.json").read_text(encoding="utf-8"))


def test_the_lock_records_exactly_the_listed_wheels_at_their_versions():
    carried = carried_packages()
    wheels = _lock()["wheels"]
    assert set(wheels) == set(carried)
    for name, entry in wheels.items():
        assert entry["version"] == carried[name]
        assert entry["file"].endswith(".whl")
        tags = entry["file"][:-4].split("-")[-3:]  # python tag, abi tag, platform tag
        assert tags[0] in ("cp312", "py312", "py3", "py2.py3") and ("manylinux" in tags[2] or tags[2] == "any"), entry[
            "file"
        ]


def unmet_requirements(
    wheels: dict[str, dict], carried: dict[str, str | None], machine: dict[str, str | None]
) -> list[str]:
    """Each wheel's Requires-Dist (markers as on the GPU machine, no extras) that nothing there satisfies."""
    unmet = []
    for name, entry in wheels.items():
        for line in entry["requires_dist"]:
            requirement = Requirement(line)
            if requirement.marker is not None and not requirement.marker.evaluate(GPU_ENVIRONMENT):
                continue  # an extra, or another platform
            needed = _norm(requirement.name)
            version = carried.get(needed) or machine.get(needed)
            if needed not in carried and needed not in machine:
                unmet.append(f"{name} needs {line}: neither carried nor on the GPU machine")
            elif version is not None and not requirement.specifier.contains(Version(version), prereleases=True):
                unmet.append(f"{name} needs {line}; the version there is {version}")
    return unmet


def test_every_requirement_of_a_carried_wheel_is_carried_or_on_the_gpu_machine():
    assert unmet_requirements(_lock()["wheels"], carried_packages(), machine_packages()) == []


def test_a_requirement_nobody_provides_or_a_version_too_old_is_reported():
    wheels = {
        "demo": {
            "requires_dist": [
                "no-such-package>=1",
                "torch>=99",  # the machine's 2.11 is too old
                "numpy",
                "pytest; extra == 'test'",  # an extra: ignored
                "pywin32; sys_platform == 'win32'",  # another platform: ignored
            ]
        }
    }
    unmet = unmet_requirements(wheels, {}, machine_packages())
    assert len(unmet) == 2
    assert "no-such-package" in unmet[0] and "torch>=99" in unmet[1] and "2.11.0" in unmet[1]


def test_nothing_carried_is_already_on_the_gpu_machine():
    # A carried copy of a package the machine has would shadow the machine's (torch-built) one.
    assert set(carried_packages()) & set(machine_packages()) == set()


def test_the_carried_files_recorded_fit_the_limit_with_the_working_tree():
    lock = _lock()
    carried = sum(e["bytes"] for e in lock["wheels"].values()) + sum(lock["debs"].values())
    tracked = sum((ROOT / name).stat().st_size for name in _shipped() if (ROOT / name).is_file())
    assert carried + tracked < LIMIT_BYTES
    assert set(lock["debs"]) and all(name.endswith("_amd64.deb") for name in lock["debs"])


def _shipped() -> list[str]:
    """What the device tool copies besides the carried paths: tracked files and untracked ones git does not ignore."""
    listed = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
        cwd=ROOT, capture_output=True, check=True,
    )  # fmt: skip
    return [name for name in listed.stdout.decode().split("\0") if name]


@pytest.mark.skipif(not (ROOT / ".whl" / "wheels").is_dir(), reason="no .whl/wheels here (make gpu-wheels)")
def test_the_downloaded_wheels_match_the_lock():
    spec = importlib.util.spec_from_file_location("gpu_wheels", TOOLS / "gpu_wheels.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    present = module.lock_document()
    assert present["wheels"] == _lock()["wheels"]
