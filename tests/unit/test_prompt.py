"""PromptBuilder: golden prompts, frame parts, variants, custom folders, start-up errors."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from plugnav.agent.history import HistoryEntry
from plugnav.agent.prompt import (
    PromptBuilder,
    PromptState,
    known_variants,
    load_templates,
    resolve_visual_input,
)
from plugnav.config import AgentConfig
from plugnav.core import Action, AgentSpec, ImagePart, VideoPart, render_messages
from plugnav.errors import ConfigError

GOLDEN_DIR = Path(__file__).parent / "golden"
UPDATE_ENV = "PLUGNAV_UPDATE_GOLDEN"
SPEC = AgentSpec(hfov_deg=120.0)  # Duan and Tang's camera
INSTRUCTION = (
    "Walk out of the bedroom and turn left. Go down the hallway past the red chair "
    "and stop in front of the kitchen table."
)
HISTORY = (
    HistoryEntry(1, Action.TURN_LEFT, "I see a bed and a doorway to the left; nothing done yet; turn to the door."),
    HistoryEntry(2, Action.TURN_LEFT, "The doorway is ahead; next: walk out of the bedroom."),
    HistoryEntry(3, Action.MOVE_FORWARD, "Walking to the doorway."),
    HistoryEntry(4, Action.MOVE_FORWARD, ""),
    HistoryEntry(5, Action.MOVE_FORWARD, "I am in the doorway; next: turn left into the hallway."),
    HistoryEntry(6, Action.TURN_LEFT, "The hallway and a red chair are ahead; next: walk past the chair."),
)
FRAME = np.zeros((SPEC.height, SPEC.width, 3), np.uint8)


def _state(window: int, step: int = 7) -> PromptState:
    shown = HISTORY[: step - 1]
    return PromptState(INSTRUCTION, step, 50, shown[-window:] if window else (), shown[-1] if shown else None)


def _check_golden(name: str, text: str) -> None:
    path = GOLDEN_DIR / name
    if os.environ.get(UPDATE_ENV) == "1":
        path.write_text(text, encoding="utf-8")
    assert path.exists(), f"missing golden file {path}; create it with {UPDATE_ENV}=1 pytest {__file__}"
    expected = path.read_text(encoding="utf-8")
    assert text == expected, (
        f"the rendered prompt differs from {path}. If the change is intended, regenerate with "
        f"{UPDATE_ENV}=1 pytest {__file__} and review the diff."
    )


@pytest.mark.parametrize("window", [0, 2, 5])
def test_default_prompt_matches_golden(window: int) -> None:
    builder = PromptBuilder(AgentConfig(history_window=window), SPEC, visual_input="video")
    messages = builder.build(_state(window), [FRAME, FRAME])
    _check_golden(f"prompt_default_w{window}.txt", render_messages(messages))


def test_first_step_prompt_matches_golden() -> None:
    builder = PromptBuilder(AgentConfig(), SPEC, visual_input="video")
    _check_golden("prompt_default_step1.txt", render_messages(builder.build(_state(5, step=1), [FRAME])))


def test_retry_prompt_matches_golden() -> None:
    builder = PromptBuilder(AgentConfig(history_window=2), SPEC, visual_input="images")
    state = _state(2)
    messages = builder.retry(state, builder.build(state, [FRAME, FRAME]), "I go left.", "the reply is not JSON")
    _check_golden("prompt_default_retry.txt", render_messages(messages))


def test_static_text_comes_before_history_and_frames() -> None:
    builder = PromptBuilder(AgentConfig(history_window=5), SPEC, visual_input="video")
    system = builder.build(_state(5), [FRAME, FRAME])[0]
    text = system.content[0]
    assert isinstance(text, str)
    labels = [
        "# Part 1 - Persona",
        "# Part 2 - Agent parameters",
        "# Part 3 - Human common sense",
        "# Part 4 - History",
    ]
    positions = [text.index(label) for label in labels]
    assert positions == sorted(positions)
    assert positions[2] < text.index(INSTRUCTION) < positions[3]
    # Consecutive steps share the whole system prompt up to the history.
    later = builder.build(_state(5, step=6), [FRAME, FRAME])[0].content[0]
    assert isinstance(later, str)
    assert later[: positions[3]] == text[: positions[3]]
    assert HISTORY[5].reflection in text and HISTORY[5].reflection not in later


def test_spec_values_reach_the_prompt() -> None:
    spec = AgentSpec(forward_step_m=0.5, turn_deg=30.0, hfov_deg=60.0)
    text = PromptBuilder(AgentConfig(), spec, visual_input="video").build(_state(2), [FRAME])[0].content[0]
    assert isinstance(text, str)
    for fragment in ("walk 0.50 m", "turn 30 degrees", "field of view of 60 degrees", "takes 12 turns", "50 steps"):
        assert fragment in text


def test_history_window_limits_the_lines() -> None:
    for window in (0, 2, 5):
        text = (
            PromptBuilder(AgentConfig(history_window=window), SPEC, visual_input="video")
            .build(_state(window), [FRAME])[0]
            .content[0]
        )
        assert isinstance(text, str)
        assert text.count("\n- step ") == window


def test_last_reflection_is_reactivated_even_without_history() -> None:
    builder = PromptBuilder(AgentConfig(history_window=0), SPEC, visual_input="video")
    user = builder.build(_state(0), [FRAME, FRAME])[1]
    assert f'Last time you concluded: "{HISTORY[5].reflection}"' in user.content[0]


@pytest.mark.parametrize("count", [1, 2, 4])
def test_frames_as_video_or_images(count: int) -> None:
    frames = [np.full((8, 8, 3), i, np.uint8) for i in range(count)]
    video_user = PromptBuilder(AgentConfig(), SPEC, visual_input="video").build(_state(2), frames)[1]
    videos = [p for p in video_user.content if isinstance(p, VideoPart)]
    assert len(videos) == 1 and [int(f[0, 0, 0]) for f in videos[0].frames] == list(range(count))
    image_user = PromptBuilder(AgentConfig(), SPEC, visual_input="images").build(_state(2), frames)[1]
    images = [p for p in image_user.content if isinstance(p, ImagePart)]
    assert [int(p.image[0, 0, 0]) for p in images] == list(range(count))
    assert isinstance(image_user.content[0], str) and isinstance(image_user.content[-1], str)  # text around frames


def test_frame_description_adapts_to_the_count() -> None:
    builder = PromptBuilder(AgentConfig(), SPEC, visual_input="video")
    assert "view now:" in builder.build(_state(2, step=1), [FRAME])[1].content[0]
    assert "before your last action (turn_left)" in builder.build(_state(2), [FRAME] * 2)[1].content[0]
    assert "seen 2 actions ago" in builder.build(_state(2), [FRAME] * 3)[1].content[0]


def test_templates_are_compiled_once() -> None:
    assert load_templates(AgentConfig()) is load_templates(AgentConfig(history_window=0))


def test_variants() -> None:
    assert {"default", "compact"} <= set(known_variants())
    compact = PromptBuilder(AgentConfig(prompt="compact"), SPEC, visual_input="video").build(_state(2), [FRAME])
    assert (
        compact[0].content[0]
        != PromptBuilder(AgentConfig(), SPEC, visual_input="video").build(_state(2), [FRAME])[0].content[0]
    )
    assert INSTRUCTION in compact[0].content[0]


def test_unknown_variant_lists_the_known_ones() -> None:
    with pytest.raises(ConfigError, match=r"unknown prompt variant 'nope'.*compact, default"):
        PromptBuilder(AgentConfig(prompt="nope"), SPEC, visual_input="video")


def _write(folder: Path, system: str, user: str, retry: str | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "system.j2").write_text(system, encoding="utf-8")
    (folder / "user.j2").write_text(user, encoding="utf-8")
    if retry is not None:
        (folder / "retry.j2").write_text(retry, encoding="utf-8")
    return folder


def test_custom_prompt_dir(tmp_path: Path) -> None:
    folder = _write(tmp_path / "mine", "Go: {{ instruction }}", "Step {{ step }}. {{ frames }} JSON please.")
    builder = PromptBuilder(AgentConfig(prompt_dir=str(folder), prompt="ignored"), SPEC, visual_input="images")
    system, user = builder.build(_state(2), [FRAME, FRAME])
    assert system.content == (f"Go: {INSTRUCTION}",)
    assert user.content[0] == "Step 7." and user.content[-1] == "JSON please."
    assert sum(isinstance(p, ImagePart) for p in user.content) == 2
    retry = builder.retry(_state(2), [system, user], "bad", "why")  # retry.j2 falls back to the default
    assert "Your reply could not be used: why." in retry[-1].content[0]


def test_custom_prompt_without_frames_marker_puts_frames_last(tmp_path: Path) -> None:
    folder = _write(tmp_path / "nomarker", "S", "U")
    user = PromptBuilder(AgentConfig(prompt_dir=str(folder)), SPEC, visual_input="video").build(_state(2), [FRAME])[1]
    assert user.content[0] == "U" and isinstance(user.content[1], VideoPart) and len(user.content) == 2


def test_missing_variable_fails_at_start_up_naming_file_and_variable(tmp_path: Path) -> None:
    folder = _write(tmp_path / "typo", "{{ instruction }}", "{% if step > 1 %}{{ last_reflexion }}{% endif %}")
    with pytest.raises(ConfigError, match=r"user\.j2.*last_reflexion"):
        PromptBuilder(AgentConfig(prompt_dir=str(folder)), SPEC, visual_input="video")


def test_missing_attribute_fails_at_start_up(tmp_path: Path) -> None:
    folder = _write(tmp_path / "attr", "{{ spec.fov }}", "{{ frames }}")
    with pytest.raises(ConfigError, match=r"system\.j2.*fov"):
        PromptBuilder(AgentConfig(prompt_dir=str(folder)), SPEC, visual_input="video")


def test_syntax_error_names_the_file_and_line(tmp_path: Path) -> None:
    folder = _write(tmp_path / "syntax", "ok\n{% if %}", "{{ frames }}")
    with pytest.raises(ConfigError, match=r"system\.j2:2: syntax error"):
        PromptBuilder(AgentConfig(prompt_dir=str(folder)), SPEC, visual_input="video")


def test_frames_marker_only_in_user_template(tmp_path: Path) -> None:
    folder = _write(tmp_path / "marker", "{{ frames }}", "{{ frames }}")
    with pytest.raises(ConfigError, match=r"system\.j2.*frames"):
        PromptBuilder(AgentConfig(prompt_dir=str(folder)), SPEC, visual_input="video")


def test_prompt_dir_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="is not a folder"):
        PromptBuilder(AgentConfig(prompt_dir=str(tmp_path / "absent")), SPEC, visual_input="video")
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "system.j2").write_text("x", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"has no user\.j2"):
        PromptBuilder(AgentConfig(prompt_dir=str(tmp_path / "half")), SPEC, visual_input="video")


def test_resolve_visual_input() -> None:
    assert resolve_visual_input("auto", "video") == "video"
    assert resolve_visual_input("auto", "images") == "images"
    assert resolve_visual_input("images", "video") == "images"
    with pytest.raises(ConfigError, match="visual_input"):
        resolve_visual_input("gif", "video")
    with pytest.raises(ConfigError, match="resolve 'auto'"):
        PromptBuilder(AgentConfig(), SPEC, visual_input="auto")


@pytest.mark.parametrize("variant", ["default", "compact"])
def test_the_prompt_states_the_instruction_language_when_the_episode_has_one(variant: str) -> None:
    builder = PromptBuilder(AgentConfig(prompt=variant), SPEC, visual_input="images")
    with_language = PromptState(INSTRUCTION, 1, 50, (), None, language="Hindi")
    text = render_messages(builder.build(with_language, [FRAME]))
    assert "It is written in Hindi." in text
    assert "It is written in" not in render_messages(builder.build(_state(0, step=1), [FRAME]))
