"""The core installs without the heavy extras, and `plugnav --version` / `--help` work there.

Builds a fresh virtualenv, so it needs the package index (PyPI, or pip's cache) to fetch the core
dependencies.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from plugnav import __version__

pytestmark = pytest.mark.slow

REPO_ROOT = Path(__file__).resolve().parents[2]
HEAVY_MODULES = ("torch", "transformers", "openai", "xgrammar", "ray")  # extras only
PACKAGING_FILES = ("pyproject.toml", "README.md")  # what setuptools reads besides src/
INSTALL_TIMEOUT_S = 600  # a cold pip cache on a slow link; warm it takes well under a minute


def copy_package_source(target: Path) -> Path:
    """What a clone holds for packaging, copied so the build writes nothing into the working tree."""
    assert (REPO_ROOT / "pyproject.toml").is_file(), f"no pyproject.toml at {REPO_ROOT}"
    target.mkdir()
    for name in PACKAGING_FILES:
        shutil.copy2(REPO_ROOT / name, target / name)
    shutil.copytree(REPO_ROOT / "src", target / "src", ignore=shutil.ignore_patterns("*.egg-info", "__pycache__"))
    return target


def run(command: list[str], timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout)


def test_core_install_has_no_heavy_extras(tmp_path: Path) -> None:
    source = copy_package_source(tmp_path / "source")
    env_dir = tmp_path / "core-venv"
    venv.create(env_dir, with_pip=False)  # this interpreter's pip installs into it: no ensurepip
    python = env_dir / "bin" / "python"
    # --no-compile: nothing here needs the .pyc files pip would write for each installed module.
    options = ("--quiet", "--no-compile", "--disable-pip-version-check")
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install", *options]
    install = run([*pip, str(source)], timeout=INSTALL_TIMEOUT_S)
    assert install.returncode == 0, install.stdout + install.stderr

    command = env_dir / "bin" / "plugnav"
    version = run([str(command), "--version"])
    assert version.returncode == 0, version.stderr
    assert __version__ in version.stdout
    help_text = run([str(command), "--help"])
    assert help_text.returncode == 0, help_text.stderr
    assert "episodes" in help_text.stdout

    probe = "import importlib.util, sys; print(' '.join(m for m in sys.argv[1:] if importlib.util.find_spec(m)))"
    importable = run([str(python), "-c", probe, *HEAVY_MODULES])
    assert importable.returncode == 0, importable.stderr
    assert importable.stdout.split() == [], f"the core install pulled in {importable.stdout.strip()}"
    assert run([str(python), "-c", "import plugnav.core, plugnav.data.r2r, plugnav.scoring.metrics"]).returncode == 0
