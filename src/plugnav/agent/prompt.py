"""Prompt building: jinja2 templates + spec + history + frames -> ``list[Message]``.

Layout, and why. Servers with prefix caching (vLLM keys its cache on token blocks, image hashes
folded in) reuse a prompt only up to its first changed token, so the text is ordered from the
most static to the most dynamic:

    system message
        Part 1 Persona                   -- the same for the whole run
        Part 2 Agent parameters          -- the same for the whole run (spec, step budget)
        Part 3 Human common sense        -- the same for the whole run
        The instruction                  -- the same for every step of an episode
        Part 4 History                   -- changes every step
    user message
        step and steps left, "last time you concluded: ...", what the frames are,
        the frames (one video part or k image parts), the demand for one JSON object

The four labelled parts stay together in the system prompt, as the paper's design has them, and
the instruction sits between the static parts and the history: that keeps everything static
(run and episode) in one prefix that is computed once per episode and reused at every step after,
while the history and the frames, which change every step, close the prompt. (In Duan and Tang's design
the user prompt "gives the instruction"; it moved to the end of the static prefix for caching, and the user
prompt refers to it.)

Templates are package data under ``agent/prompts/<variant>/`` (``system.j2``, ``user.j2`` and
``retry.j2``, the message that re-asks after an unusable reply); ``AgentConfig.prompt`` names a
variant, ``AgentConfig.prompt_dir`` a folder of one's own (``retry.j2`` optional there: the default
one is used). Each folder's templates are compiled once per process and checked when first
loaded: an unknown variable, a syntax error or a misplaced ``{{ frames }}`` is a ``ConfigError``
at start-up, never a blank in a prompt.

Template variables (the same for all three templates; ``error`` only in ``retry.j2``):
    spec (``AgentSpec``), actions (action names), max_steps, instruction, history (list of
    ``{step, action, reflection}``, oldest first), history_window, step (1-based), steps_left
    (this step included), last_action and last_reflection ("" at the first step), frame_count,
    visual_input ("video" or "images"), max_reflection_chars, frames (where the frames go in
    ``user.j2``; at the end when the template leaves it out).
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jinja2
import jinja2.meta
import numpy as np

from plugnav.agent.history import HistoryEntry
from plugnav.agent.options import LOOK_NEVER, option_templates, resolve_look_around
from plugnav.config import AgentConfig
from plugnav.core import Action, AgentSpec, ImagePart, Message, VideoPart
from plugnav.errors import ConfigError

PROMPTS_DIR = Path(__file__).parent / "prompts"
"""The shipped prompt variants, one folder each."""

VISUAL_INPUTS = ("video", "images")
"""How frames reach the model: one ``VideoPart``, or one ``ImagePart`` per frame."""

PROMPT_ACTION_ORDER: tuple[Action, ...] = (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT, Action.STOP)
"""The order the prompt lists the actions in: moving ones first, stop last."""


REQUIRED_TEMPLATES = ("system.j2", "user.j2")
RETRY_TEMPLATE = "retry.j2"
FRAMES_MARKER = "\x1eplugnav-frames\x1e"
"""What ``{{ frames }}`` renders to; the builder splits the user text there and puts the frames in."""

CONTEXT_VARIABLES = frozenset(
    {
        "spec",
        "actions",
        "max_steps",
        "instruction",
        "language",
        "history",
        "history_window",
        "step",
        "steps_left",
        "last_action",
        "last_reflection",
        "frame_count",
        "visual_input",
        "max_reflection_chars",
        "frames",
    }
)
RETRY_VARIABLES = CONTEXT_VARIABLES | {"error"}


LANGUAGE_NAMES = {"en-US": "English (US)", "en-IN": "English (India)", "hi-IN": "Hindi", "te-IN": "Telugu"}
"""RxR-CE's language codes as the prompt names them."""


def language_name(code: str | None) -> str:
    """The prompt's name of an instruction language code; ``""`` for none, the code itself when unknown."""
    return "" if not code else LANGUAGE_NAMES.get(code, code)


def resolve_visual_input(cfg_value: str, backend_prefers: str) -> str:
    """``"auto"`` -> what the backend prefers; ``"video"``/``"images"`` stay; anything else is an error."""
    value = backend_prefers if cfg_value == "auto" else cfg_value
    if value not in VISUAL_INPUTS:
        raise ConfigError(f"agent.visual_input must be auto, video or images; got {value!r}")
    return value


STRATEGY_FOLDERS = frozenset({"waypoints", "options"})
"""Folders under ``agent/prompts/`` that belong to other strategies and options, not seed variants."""


def known_variants() -> list[str]:
    """Names of the shipped seed prompt variants (folders under ``agent/prompts/`` with a system.j2)."""
    return sorted(
        p.name for p in PROMPTS_DIR.iterdir() if (p / "system.j2").is_file() and p.name not in STRATEGY_FOLDERS
    )


@dataclass(frozen=True)
class PromptTemplates:
    """The compiled templates of one prompt folder."""

    folder: Path
    system: jinja2.Template
    user: jinja2.Template
    retry: jinja2.Template


def load_templates(config: AgentConfig) -> PromptTemplates:
    """The compiled, checked templates ``config`` selects (``prompt_dir`` wins over ``prompt``).

    Raises:
        ConfigError: unknown variant, missing file, syntax error, unknown variable.
    """
    if config.prompt_dir:
        folder = Path(config.prompt_dir).expanduser().resolve()
        if not folder.is_dir():
            raise ConfigError(f"agent.prompt_dir: {folder} is not a folder (expected one with system.j2 and user.j2)")
        for name in REQUIRED_TEMPLATES:
            if not (folder / name).is_file():
                raise ConfigError(
                    f"agent.prompt_dir: {folder} has no {name} (a prompt folder needs system.j2 and user.j2)"
                )
    else:
        variants = known_variants()
        if config.prompt not in variants:
            raise ConfigError(f"agent.prompt: unknown prompt variant {config.prompt!r}. Known: {', '.join(variants)}")
        folder = PROMPTS_DIR / config.prompt
    return _compile_folder(folder)


@functools.cache
def _compile_folder(folder: Path) -> PromptTemplates:
    # The default variant is the loader's second path, so a user folder may leave out retry.j2.
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader([str(folder), str(PROMPTS_DIR / "default")]),
        undefined=jinja2.StrictUndefined,
        autoescape=False,  # plain-text prompts, not HTML
        trim_blocks=True,
        lstrip_blocks=True,
        keep_trailing_newline=False,
        auto_reload=False,
    )
    compiled = {
        name: _compile(env, name, CONTEXT_VARIABLES if name != RETRY_TEMPLATE else RETRY_VARIABLES)
        for name in (*REQUIRED_TEMPLATES, RETRY_TEMPLATE)
    }
    templates = PromptTemplates(folder, compiled["system.j2"], compiled["user.j2"], compiled[RETRY_TEMPLATE])
    _check_renders(templates)
    return templates


def _compile(env: jinja2.Environment, name: str, allowed: frozenset[str]) -> jinja2.Template:
    assert env.loader is not None
    source, filename, _ = env.loader.get_source(env, name)
    try:
        unknown = jinja2.meta.find_undeclared_variables(env.parse(source, name, filename)) - allowed
        template = env.get_template(name)
    except jinja2.TemplateSyntaxError as exc:
        raise ConfigError(f"prompt template {filename}:{exc.lineno}: syntax error: {exc.message}") from None
    if unknown:
        raise ConfigError(
            f"prompt template {filename}: unknown variable(s) {', '.join(sorted(unknown))}; "
            f"a template can use: {', '.join(sorted(allowed))}"
        )
    return template


def _check_renders(templates: PromptTemplates) -> None:
    """Render every template with sample contexts (first step, later step), so bad attributes fail now."""
    spec, config = AgentSpec(), AgentConfig()
    history = (HistoryEntry(1, Action.TURN_LEFT, "I see a door."), HistoryEntry(2, Action.MOVE_FORWARD, ""))
    samples = (
        (PromptState("Walk to the door.", 1, 50, (), None), "video", 1),
        (PromptState("Walk to the door.", 3, 50, history, history[-1], "English (India)"), "images", 2),
    )
    for state, visual_input, frame_count in samples:
        sample = _context(config, spec, visual_input, state, frame_count)
        counts = {
            "system.j2": _render(templates.system, sample).count(FRAMES_MARKER),
            "user.j2": _render(templates.user, sample).count(FRAMES_MARKER),
            RETRY_TEMPLATE: _render(templates.retry, {**sample, "error": "the reply is empty"}).count(FRAMES_MARKER),
        }
        for name, count in counts.items():
            if count > (1 if name == "user.j2" else 0):
                where = "once, in user.j2" if name != "user.j2" else "at most once"
                raise ConfigError(f"prompt template {templates.folder / name}: {{{{ frames }}}} may appear {where}")


def _render(template: jinja2.Template, context: Mapping[str, Any]) -> str:
    try:
        return template.render(context)
    except jinja2.UndefinedError as exc:
        raise ConfigError(f"prompt template {template.filename}: {exc.message}") from None


@dataclass(frozen=True)
class PromptState:
    """Where the episode stands, as the prompt tells it."""

    instruction: str  # the episode's route instruction
    step: int  # this step's 1-based number
    max_steps: int  # the runner's step budget
    history: tuple[HistoryEntry, ...]  # the window of past entries to show, oldest first
    last: HistoryEntry | None  # the latest entry: its reflection is re-activated even when the window is 0
    language: str = ""  # the instruction's language in words ("Hindi (India)"); "" when the episode does not say


def _context(
    config: AgentConfig, spec: AgentSpec, visual_input: str, state: PromptState, frame_count: int
) -> dict[str, Any]:
    last = state.last
    return {
        "spec": spec,
        "actions": [a.value for a in PROMPT_ACTION_ORDER],
        "max_steps": state.max_steps,
        "instruction": state.instruction,
        "language": state.language,
        "history": [{"step": e.step, "action": e.action.value, "reflection": e.reflection} for e in state.history],
        "history_window": config.history_window,
        "step": state.step,
        "steps_left": state.max_steps - state.step + 1,
        "last_action": last.action.value if last is not None else "",
        "last_reflection": last.reflection if last is not None else "",
        "frame_count": frame_count,
        "visual_input": visual_input,
        "max_reflection_chars": config.reflection_max_chars,
        "frames": FRAMES_MARKER,
    }


class PromptBuilder:
    """Renders one step's conversation for a fixed config, embodiment and visual-input mode.

    Construction loads (once per process) and checks the templates, so template errors surface
    when the agent is built, before any episode runs.
    """

    def __init__(self, config: AgentConfig, spec: AgentSpec, *, visual_input: str) -> None:
        if visual_input not in VISUAL_INPUTS:
            raise ConfigError(f"visual_input must be video or images (resolve 'auto' first); got {visual_input!r}")
        self.config = config
        self.spec = spec
        self.visual_input = visual_input
        self.templates = load_templates(config)

    def build(self, state: PromptState, frames: Sequence[np.ndarray], frame_ids: Sequence[int] = ()) -> list[Message]:
        """The system and user messages for one step.

        Args:
            state: the step's text context.
            frames: ``(H, W, 3)`` uint8, oldest first.
            frame_ids: the frames' indices in the episode (0 = the start), kept in the parts for the record.
        """
        if not frames:
            raise ValueError("a prompt needs at least the current frame")
        if frame_ids and len(frame_ids) != len(frames):
            raise ValueError(f"{len(frames)} frames but {len(frame_ids)} frame ids")
        ids = tuple(frame_ids)
        context = _context(self.config, self.spec, self.visual_input, state, len(frames))
        system = Message("system", (_render(self.templates.system, context).strip(),))
        before, marker, after = _render(self.templates.user, context).partition(FRAMES_MARKER)
        parts: list[str | ImagePart | VideoPart] = [before.strip()] if before.strip() else []
        if self.visual_input == "video":
            parts.append(VideoPart(tuple(frames), ids))
        else:
            parts.extend(ImagePart(frame, ids[k] if ids else None) for k, frame in enumerate(frames))
        if marker and after.strip():
            parts.append(after.strip())
        return [system, Message("user", tuple(parts))]

    def retry(self, state: PromptState, messages: Sequence[Message], reply: str, error: str) -> list[Message]:
        """``messages`` + the unusable ``reply`` + a user message that states ``error`` and asks again."""
        context = {**_context(self.config, self.spec, self.visual_input, state, 0), "error": error}
        text = _render(self.templates.retry, context).strip()
        return [*messages, Message("assistant", (reply,)), Message("user", (text,))]


def hash_templates(files: Sequence[tuple[str, Path]]) -> str:
    """SHA-256 (first 16 hex digits) over ``(name, path)`` pairs, in order: names and contents both count."""
    digest = hashlib.sha256()
    for name, path in files:
        digest.update(name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def template_hash(config: AgentConfig) -> str:
    """The seed strategy's :func:`hash_templates` of the prompt templates ``config`` selects.

    A fine-tuned checkpoint records it. The look-around and stop-check templates count only when
    those options are on, so a default configuration hashes as it always has.

    Raises:
        ConfigError: the templates cannot be loaded (see :func:`load_templates`).
    """
    folder = load_templates(config).folder
    files = [
        (name, folder / name if (folder / name).is_file() else PROMPTS_DIR / "default" / name)
        for name in (*REQUIRED_TEMPLATES, RETRY_TEMPLATE)
    ]
    files += option_templates(resolve_look_around(config.look_around, LOOK_NEVER), config.stop_votes)
    return hash_templates(files)
