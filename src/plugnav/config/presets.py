"""Protocol presets: named sets of ``--set`` overrides (``--preset paper|vlnce|rxr``)."""

from __future__ import annotations

from typing import Any

PRESETS: dict[str, dict[str, Any]] = {
    # The seed paper's protocol: first 20 episodes, 50 steps, 256x256 RGB at HFOV 120.
    "paper": {
        "spec.width": 256,
        "spec.height": 256,
        "spec.hfov_deg": 120.0,
        "spec.forward_step_m": 0.25,
        "spec.turn_deg": 15.0,
        "run.max_steps": 50,
        "run.limit": 20,
    },
    # VLN-CE's standard evaluation: every episode, 500 steps, RGB 224x224 at HFOV 90, episodes grouped by scene.
    # Differs from VLN-CE in depth: it is rendered at the RGB size (224x224), not VLN-CE's 256x256, and nDTW
    # uses exact DTW unless metrics.dtw = fastdtw.
    "vlnce": {
        "spec.width": 224,
        "spec.height": 224,
        "spec.hfov_deg": 90.0,
        "spec.forward_step_m": 0.25,
        "spec.turn_deg": 15.0,
        "run.max_steps": 500,
        "run.limit": 0,
        "run.order": "habitat",
    },
    # VLN-CE's RxR-CE task (habitat_extensions/config/rxr_vlnce_english_task.yaml): 30 degree turns, 640x480 RGB
    # at HFOV 79, sensor and agent 0.88 m high, radius 0.18 m, success within 3 m, 500 steps.
    "rxr": {
        "spec.turn_deg": 30.0,
        "spec.width": 640,
        "spec.height": 480,
        "spec.hfov_deg": 79.0,
        "spec.camera_height_m": 0.88,
        "spec.agent_height_m": 0.88,
        "spec.radius_m": 0.18,
        "spec.forward_step_m": 0.25,
        "run.max_steps": 500,
    },
}
"""Each preset's overrides, applied after the defaults and before a config file and ``--set``."""

PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)
"""The names ``--preset`` accepts, in order."""
