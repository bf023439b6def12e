"""After the embedded simulator has rendered (Mesa's libLLVM mapped), loading the transformers backend must not
crash the process (triton's LLVM clashes with Mesa's: a segmentation fault without the guard)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytestmark = [pytest.mark.hf, pytest.mark.miniworld]

SCRIPT = textwrap.dedent(
    """
    import os, sys
    os.environ["HF_HUB_OFFLINE"] = "1"
    import numpy as np
    from plugnav.config import HFConfig, SimConfig, VLMConfig
    from plugnav.core import GenerationSettings, AgentSpec, Message, VideoPart
    from plugnav.sim.factory import make_simulator
    from plugnav.sim.house.episodes import make_episodes

    sim = make_simulator(SimConfig(), AgentSpec())
    obs = sim.reset(make_episodes("val_unseen", 1)[0])  # renders: Mesa's llvmpipe is loaded now
    from plugnav.vlm.hf import HFVisionLanguageModel

    model = HFVisionLanguageModel(VLMConfig(model=sys.argv[1]), HFConfig(min_pixels=50176))
    settings = GenerationSettings(max_new_tokens=4, temperature=0.0)
    (c,) = model.generate([[Message("user", ("go", VideoPart((obs.rgb, obs.rgb))))]], settings)
    print("generated", c.completion_tokens, "triton blocked:", sys.modules.get("triton", 0) is None)
    sim.close()
    """
)


def test_hf_backend_loads_after_rendering(tiny_checkpoint: Path) -> None:
    if importlib.util.find_spec("miniworld") is None:  # importing it here would open a GL window
        pytest.skip("miniworld is not installed")
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tiny_checkpoint)], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "generated 4" in done.stdout
    if Path("/proc/self/maps").exists() and "triton" in done.stdout:
        assert "triton blocked: True" in done.stdout
