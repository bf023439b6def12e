"""`make gpu-wheels`: the wheels and Debian packages the GPU check carries, downloaded here, checked and sized.

Downloads every wheel of tools/gpu_wheels.txt for CPython 3.12 on manylinux x86_64 into .whl/wheels (no
dependencies: the list is complete by itself), the EGL/GL loader Debian packages into .whl/deb, and records each
wheel's file, size, sha256 and Requires-Dist in tools/gpu_wheels.lock.json (the test suite checks that lock
without downloading). Fails when the carried files and the working tree together exceed the limit.

    python tools/gpu_wheels.py            # download, record, check the size
    python tools/gpu_wheels.py --verify   # the wheels present match the lock (no network)
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LIST = ROOT / "tools" / "gpu_wheels.txt"
LOCK = ROOT / "tools" / "gpu_wheels.lock.json"
CARRY = ROOT / ".whl"
WHEELS = CARRY / "wheels"
DEBS = CARRY / "deb"
# The GL vendor-neutral loaders; NVIDIA's driver supplies the EGL implementation (no Mesa: it does not fit).
DEB_PACKAGES = ("libegl1", "libglvnd0", "libopengl0", "libgl1", "libglx0", "libgles2")
LIMIT_MIB = 60  # carried files + working tree; the device tool moves at most 64 MiB
PLATFORMS = ("manylinux_2_28_x86_64", "manylinux_2_27_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64")
MIB = 1 << 20


def pinned() -> list[str]:
    """``name==version`` lines of the list, comments dropped."""
    lines = (line.split("#", 1)[0].strip() for line in LIST.read_text(encoding="utf-8").splitlines())
    return [line for line in lines if line]


def normalise(name: str) -> str:
    """A distribution name as pip compares them (PEP 503)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def wheel_metadata(path: Path) -> tuple[str, str, list[str]]:
    """Name, version and Requires-Dist lines of a wheel, read from its METADATA."""
    with zipfile.ZipFile(path) as archive:
        member = next(n for n in archive.namelist() if n.endswith(".dist-info/METADATA"))
        text = archive.read(member).decode("utf-8")
    headers = text.split("\n\n", 1)[0].splitlines()
    field = {key: [] for key in ("Name", "Version", "Requires-Dist")}
    for line in headers:
        key, _, value = line.partition(": ")
        if key in field:
            field[key].append(value.strip())
    return field["Name"][0], field["Version"][0], field["Requires-Dist"]


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def working_tree_bytes() -> int:
    """Bytes of the files the device tool copies: tracked ones and untracked ones git does not ignore."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        check=True,
        capture_output=True,
    ).stdout.split(b"\0")
    paths = {ROOT / name.decode() for name in listed if name}
    return sum(p.stat().st_size for p in paths if p.is_file())


def commit() -> str:
    """The working tree's short commit, with ``-dirty`` when it has uncommitted changes."""
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    dirty = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True)
    return (head.stdout.strip() or "unknown") + ("-dirty" if dirty.stdout.strip() else "")


def carried_bytes() -> int:
    return sum(p.stat().st_size for p in CARRY.rglob("*") if p.is_file()) if CARRY.is_dir() else 0


def download() -> None:
    WHEELS.mkdir(parents=True, exist_ok=True)
    DEBS.mkdir(parents=True, exist_ok=True)
    platforms = [arg for platform in PLATFORMS for arg in ("--platform", platform)]
    subprocess.run(
        [
            *(sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:"),
            *("--python-version", "3.12", "--implementation", "cp", "--abi", "cp312", *platforms),
            *("--dest", str(WHEELS), *pinned()),
        ],
        check=True,
    )
    if not any(DEBS.glob("*.deb")):
        subprocess.run(["apt-get", "update", "-qq"], check=True)
        subprocess.run(["apt-get", "download", "-qq", *DEB_PACKAGES], cwd=DEBS, check=True)


def lock_document() -> dict:
    """What the carried folder holds: each listed wheel's file, size, hash and requirements; each package."""
    wanted = {normalise(line.split("==")[0]): line.split("==")[1] for line in pinned()}
    wheels = {}
    for path in sorted(WHEELS.glob("*.whl")):
        name, version, requires = wheel_metadata(path)
        if wanted.get(normalise(name)) != version:
            continue  # an older download of another version: not carried
        wheels[normalise(name)] = {
            "file": path.name,
            "version": version,
            "bytes": path.stat().st_size,
            "sha256": sha256(path),
            "requires_dist": requires,
        }
    missing = sorted(set(wanted) - set(wheels))
    if missing:
        raise SystemExit(f"gpu-wheels: no wheel downloaded for {', '.join(missing)}")
    debs = {p.name: p.stat().st_size for p in sorted(DEBS.glob("*.deb"))}
    return {"python": "cp312", "platforms": list(PLATFORMS), "wheels": wheels, "debs": debs}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--verify", action="store_true", help="check the wheels present against the lock only")
    args = parser.parse_args(argv)
    if args.verify:
        recorded = json.loads(LOCK.read_text(encoding="utf-8"))
        present = lock_document()
        if present["wheels"] != recorded["wheels"]:
            print("gpu-wheels: the wheels in .whl/wheels differ from tools/gpu_wheels.lock.json", file=sys.stderr)
            return 1
        print(f"gpu-wheels: {len(present['wheels'])} wheels match the lock")
        return 0
    download()
    document = lock_document()
    (CARRY / "commit").write_text(commit() + "\n", encoding="utf-8")  # the device copy has no .git
    LOCK.write_text(json.dumps(document, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    carried, tree = carried_bytes(), working_tree_bytes()
    total = carried + tree
    print(
        f"gpu-wheels: {len(document['wheels'])} wheels and {len(document['debs'])} Debian packages in .whl: "
        f"{carried / MIB:.1f} MiB; working tree {tree / MIB:.1f} MiB; together {total / MIB:.1f} MiB "
        f"(limit {LIMIT_MIB} MiB)"
    )
    if total > LIMIT_MIB * MIB:
        print(f"gpu-wheels: {total / MIB:.1f} MiB is over the {LIMIT_MIB} MiB limit", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
