"""``plugnav eval`` with the Habitat backends but no habitat-sim: exit status 2 and the install hint, no traceback."""

import importlib.util
import json

import pytest

from plugnav.cli import main

pytestmark = pytest.mark.skipif(importlib.util.find_spec("habitat_sim") is not None, reason="habitat-sim is installed")

EPISODE = {
    "episode_id": 1,
    "trajectory_id": 4,
    "scene_id": "mp3d/7y3sRwLe3Va/7y3sRwLe3Va.glb",
    "start_position": [-16.2672, 0.1518, 0.7208],
    "start_rotation": [0.0, 0.0007963, 0.0, 0.9999997],
    "info": {"geodesic_distance": 6.4253},
    "goals": [{"position": [-12.3374, 0.1518, 4.2137], "radius": 3.0}],
    "instruction": {"instruction_text": "Go around the table and stop by the door.", "instruction_tokens": [1, 2]},
    "reference_path": [[-16.2672, 0.1518, 0.7208], [-12.3374, 0.1518, 4.2137]],
}


@pytest.mark.parametrize("backend", ["habitat", "habitat-lab"])
def test_eval_without_habitat_sim_exits_2_with_the_conda_command(backend, tmp_path, capsys):
    episodes = tmp_path / "val_unseen.json"
    episodes.write_text(json.dumps({"episodes": [EPISODE], "instruction_vocab": {"word_list": []}}))
    argv = ["eval", "--set", f"sim.backend={backend}", "--agent", "zero", "--episodes", str(episodes)]
    status = main([*argv, "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert status == 2
    assert "conda install habitat-sim headless -c conda-forge -c aihabitat" in err
    assert "Traceback" not in err
