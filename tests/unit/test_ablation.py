"""Unimodal ablations: what the model is shown changes; the simulator, the records' poses and the frames do not."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from plugnav.agent.ablation import FrameBank, ablate_instruction, ablate_overrides, choose_donors, draw
from plugnav.cli import main
from plugnav.config import build_config
from plugnav.core import Action, Episode, ImagePart, Message, VideoPart
from plugnav.errors import ConfigError
from plugnav.eval.evaluation import DEFAULT_COMPONENTS, Components, evaluate
from plugnav.eval.run_folder import read_config_document, read_records
from plugnav.eval.selection import load_episode_source
from plugnav.report.html import write_report
from plugnav.report.paired import compare_pairs
from plugnav.report.table import compare
from plugnav.scoring.records import EpisodeRecord
from plugnav.testing import PLANE_BACKEND, PlaneSimulator, ScriptedModel

SOURCE = "embedded:val_unseen:6"
BASE = {
    "run.episodes": SOURCE,
    "sim.backend": PLANE_BACKEND,
    "run.max_steps": 4,
    "run.video": "off",
    "agent.visual_input": "images",
    "spec.width": 16,
    "spec.height": 16,
}
FORWARD = json.dumps({"action": "move_forward", "reflection": "ahead"})


class BrightPlane(PlaneSimulator):
    """The plane with frames never black (its own start at step 0 is), so a blank frame stands out."""

    def _observe(self, collided: bool = False):
        observation = super()._observe(collided)
        return replace(observation, rgb=observation.rgb + 60)


def _images(conversation) -> list[np.ndarray]:
    out = []
    for message in conversation:
        for part in message.content:
            if isinstance(part, ImagePart):
                out.append(part.image)
            elif isinstance(part, VideoPart):
                out.extend(part.frames)
    return out


def _text(conversation: list[Message]) -> str:
    return "\n".join(p for m in conversation for p in m.content if isinstance(p, str))


def _untimed(record) -> EpisodeRecord:
    return replace(record, started_at=0.0, wall_time_s=0.0)


def _run(tmp_path: Path, name: str, overrides: dict, replies: list[str] | None = None) -> tuple[Path, ScriptedModel]:
    model = ScriptedModel(replies or [FORWARD])
    components = Components(
        simulator=lambda c: BrightPlane(c.spec, depth=c.sim.depth),
        model=lambda c: model if c.agent.kind == "vlm" else None,
        agent=DEFAULT_COMPONENTS.agent,
    )
    config = build_config(overrides={**BASE, **overrides})
    evaluate(config, tmp_path / name, components=components, progress=False)
    return tmp_path / name, model


def test_instruction_ablations_are_empty_or_a_seeded_word_order() -> None:
    text = "walk past the red chair and stop at the table"
    assert ablate_instruction(text, "none", "e1", 0) == text
    assert ablate_instruction(text, "empty", "e1", 0) == ""
    shuffled = ablate_instruction(text, "shuffle", "e1", 0)
    assert sorted(shuffled.split()) == sorted(text.split()) and shuffled != text
    assert shuffled == ablate_instruction(text, "shuffle", "e1", 0)
    assert shuffled != ablate_instruction(text, "shuffle", "e1", 1)


def test_a_shuffled_view_is_a_function_of_episode_step_and_seed_from_another_scene() -> None:
    episodes = load_episode_source(SOURCE)
    frames = tuple(np.full((2, 2, 3), i, np.uint8) for i in range(len(episodes)))
    bank = FrameBank(frames, tuple((e.episode_id, e.scene_id, 0) for e in episodes))
    target = episodes[0]
    picks = [bank.pick(target, step, 0, seed=3)[1] for step in range(20)]
    assert picks == [bank.pick(target, step, 0, seed=3)[1] for step in range(20)]
    donors = {e.episode_id: e for e in episodes}
    assert all(donors[p.split("/")[0]].scene_id != target.scene_id for p in picks)
    assert len(set(picks)) > 1  # steps draw different donors
    assert [bank.pick(target, s, 0, seed=4)[1] for s in range(20)] != picks
    assert choose_donors(episodes, 3, seed=1) == choose_donors(list(reversed(episodes)), 3, seed=1)
    assert draw(0, "a", 1).integers(1 << 30) == draw(0, "a", 1).integers(1 << 30)


def test_blank_vision_sends_blank_frames_records_them_and_keeps_the_real_frames_on_disk(tmp_path: Path) -> None:
    plain, plain_model = _run(tmp_path, "plain", {"run.save_frames": "on"})
    blank, blank_model = _run(tmp_path, "blank", {"run.save_frames": "on", "ablate.vision": "blank"})
    assert all(image.any() for c in plain_model.conversations for image in _images(c))
    assert all(not image.any() for c in blank_model.conversations for image in _images(c))
    # Same poses and metrics: the model's reply does not depend on the view here, the simulator is untouched.
    for a, b in zip(read_records(plain), read_records(blank), strict=True):
        assert (a.positions, a.metrics) == (b.positions, b.metrics)
        assert all(d.extras["ablation"] == {"vision": "blank", "language": "none"} for d in b.decisions)
    episode = read_records(blank)[0].episode_id
    real = np.asarray(Image.open(blank / "frames" / episode / "1.jpg"))
    shown = np.asarray(Image.open(blank / "frames" / episode / "1_shown.jpg"))
    assert real.mean() > 5 and shown.max() < 5  # the real frame on disk, what the model saw beside it
    assert read_config_document(blank)["config"]["ablate"]["vision"] == "blank"
    summary = json.loads((blank / "summary.json").read_text())
    assert summary["ablation"] == {"vision": "blank", "language": "none", "seed": 0, "applies": True}
    assert "(ablated: vision=blank)" in compare([blank])
    assert "ablated: vision=blank (seed 0)" in write_report(blank).read_text()


def test_shuffled_views_come_from_other_episodes_and_noise_is_seeded(tmp_path: Path) -> None:
    shuffled, _ = _run(tmp_path, "shuffle", {"ablate.vision": "shuffle", "ablate.pool": 4, "run.batch": 2})
    records = read_records(shuffled)
    sources = [d.extras["ablation"]["frame"] for r in records for d in r.decisions]
    own = {r.episode_id for r in records}
    assert sources and len(set(sources)) > 1
    for record in records:
        assert all(d.extras["ablation"]["frame"].split("/")[0] != record.episode_id for d in record.decisions)
    again, _ = _run(tmp_path, "again", {"ablate.vision": "shuffle", "ablate.pool": 4})  # single, not lockstep
    assert [d.extras for r in read_records(again) for d in r.decisions] == [
        d.extras for r in records for d in r.decisions
    ]
    assert own  # every episode ran
    _, first = _run(tmp_path, "noise1", {"ablate.vision": "noise", "ablate.seed": 5})
    _, second = _run(tmp_path, "noise2", {"ablate.vision": "noise", "ablate.seed": 5})
    for a, b in zip(first.conversations, second.conversations, strict=True):
        assert all(np.array_equal(x, y) for x, y in zip(_images(a), _images(b), strict=True))
    assert _images(first.conversations[0])[0].std() > 30  # uniform noise, not a flat frame


def test_language_ablation_changes_the_prompt_not_the_record(tmp_path: Path) -> None:
    empty, model = _run(tmp_path, "empty", {"ablate.language": "empty"})
    records = read_records(empty)
    episode = load_episode_source(SOURCE)[0]
    assert records[0].instruction == episode.instruction_text  # the record keeps the real instruction
    assert episode.instruction_text not in _text(model.conversations[0])
    assert records[0].decisions[0].extras["ablation"]["instruction"] == ""
    shuffled, model = _run(tmp_path, "shuffled", {"ablate.language": "shuffle"})
    shown = read_records(shuffled)[0].decisions[0].extras["ablation"]["instruction"]
    assert shown in _text(model.conversations[0]) and sorted(shown.split()) == sorted(episode.instruction_text.split())


def test_waypoint_numbers_are_drawn_on_the_frame_the_model_is_shown(tmp_path: Path) -> None:
    choice = json.dumps({"choice": 1, "reflection": "go"})
    _, model = _run(
        tmp_path,
        "wp",
        {
            "agent.strategy": "waypoints",
            "agent.look_around": "never",
            "ablate.vision": "blank",
            "spec.width": 64,
            "spec.height": 64,
        },
        [choice],
    )
    images = [image for c in model.conversations for image in _images(c)]
    assert images and all(image.any() for image in images)  # the overlay is on the blank frame
    assert all((image == 0).mean() > 0.3 for image in images)  # and the rest of it is blank


@pytest.mark.parametrize("kind", ["forward", "oracle", "waypoints-oracle"])
def test_baselines_and_oracles_record_the_ablation_as_not_applying_and_are_unchanged(tmp_path: Path, kind) -> None:
    plain, _ = _run(tmp_path, "plain", {"agent.kind": kind, "run.max_steps": 8})
    ablated, _ = _run(
        tmp_path,
        "ablated",
        {"agent.kind": kind, "run.max_steps": 8, "ablate.vision": "shuffle", "ablate.language": "empty"},
    )
    assert [_untimed(r) for r in read_records(plain)] == [_untimed(r) for r in read_records(ablated)]
    summary = json.loads((ablated / "summary.json").read_text())
    assert summary["ablation"]["applies"] is False and "does not apply" in summary["ablation"]["note"]
    assert "ablation not applying: vision=shuffle, language=empty" in compare([ablated])
    assert "reliance" not in compare_pairs([plain, ablated])


def test_compare_reports_the_reliance_of_a_run_on_its_ablated_twin(tmp_path: Path) -> None:
    def by_view(conversation) -> str:  # walks only when it sees a non-blank frame
        return FORWARD if _images(conversation)[-1].any() else json.dumps({"action": "stop", "reflection": "x"})

    plain, _ = _run(tmp_path, "plain", {"run.max_steps": 3}, None)
    model = ScriptedModel(by_view)
    components = Components(lambda c: BrightPlane(c.spec), lambda c: model, DEFAULT_COMPONENTS.agent)
    blind = tmp_path / "blind"
    evaluate(
        # How episodes are executed may differ between twins (an execution key): they still pair.
        build_config(overrides={**BASE, "run.max_steps": 3, "ablate.vision": "blank", "run.max_consecutive_errors": 5}),
        blind,
        components=components,
        progress=False,
    )
    text = compare_pairs([plain, blind])
    assert "Vision reliance (plain minus its vision=blank twin blind): SR" in text
    assert "McNemar p = " in text
    assert all(r.decisions[0].action == Action.STOP.value for r in read_records(blind))


def test_the_ablate_flag_sets_the_section_and_bad_modes_are_one_line(tmp_path: Path, capsys) -> None:
    assert ablate_overrides(["vision=shuffle", "language=empty"]) == {
        "ablate.vision": "shuffle",
        "ablate.language": "empty",
    }
    with pytest.raises(ConfigError, match="--ablate expects"):
        ablate_overrides(["colour=red"])
    with pytest.raises(ConfigError, match=r"ablate\.vision. must be one of none, blank, shuffle, noise"):
        build_config(overrides={"ablate.vision": "dark"})
    code = main(["eval", "--agent", "zero", "--ablate", "vision=dark", "--out", str(tmp_path / "r")])
    assert code != 0
    assert "ablate.vision" in capsys.readouterr().err


def test_episodes_of_one_scene_only_fall_back_to_other_episodes() -> None:
    episodes = [Episode(f"e{i}", "one", "go", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (1.0, 0.0, 0.0)) for i in range(3)]
    bank = FrameBank(
        tuple(np.zeros((1, 1, 3), np.uint8) for _ in episodes), tuple((e.episode_id, "one", 0) for e in episodes)
    )
    assert all(bank.pick(episodes[0], s, 0, 0)[1].split("/")[0] != "e0" for s in range(10))


def test_a_sweep_takes_the_ablation_as_a_grid_axis(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sweep"
    args = ["sweep", "--agent", "zero", "--episodes", "embedded:val_unseen:1", "--set", f"sim.backend={PLANE_BACKEND}"]
    assert main([*args, "--ablate", "vision=none,blank", "--out", str(out)]) == 0
    cells = json.loads((out / "sweep.json").read_text())["cells"]
    assert sorted(c["settings"]["ablate.vision"] for c in cells) == ["blank", "none"]
    assert "ablate.vision" in capsys.readouterr().out
