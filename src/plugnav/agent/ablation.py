"""Unimodal ablations: the one place where an observation and an episode become what a model-driven agent is shown.

:class:`AblatedAgent` wraps any agent (every strategy, a strategy of one's own): it hands the wrapped agent
an episode whose instruction is empty or word-shuffled and observations whose views (``rgb`` and the panorama's)
are blank, noise, or views of another episode of the same episode file. Depth, the pose and the simulator are
untouched, so waypoints are still drawn from the real depth, and the overlays a strategy draws land on the frame
the model is shown. Every draw is a function of (episode id, step, view, seed) alone, so single, lockstep,
worker and Ray runs show the same frames. Each decision records what was shown in ``extras["ablation"]`` and,
for an ablated view, the shown frame as the picture ``shown`` (the run folder's real frames stay real).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from plugnav.config import AblationConfig
from plugnav.core import Action, Agent, AgentSpec, Episode, Observation, Simulator, StepProgram
from plugnav.errors import ConfigError, PlugnavError

BANK_VIEWS = 4  # views per donor episode: its start, then each quarter turn to the left
SHOWN_PICTURE = "shown"  # the run folder's frames/<episode>/<step>_shown.jpg: the ablated view the model got


def ablation_active(config: AblationConfig) -> bool:
    """Whether ``config`` changes anything a model is shown."""
    return config.vision != "none" or config.language != "none"


def ablation_label(config: AblationConfig) -> str:
    """``vision=shuffle, language=empty`` (only the ablated parts); ``""`` when nothing is ablated."""
    parts = [f"{name}={value}" for name, value in (("vision", config.vision), ("language", config.language))]
    return ", ".join(p for p in parts if not p.endswith("=none"))


def draw(seed: int, *parts: object) -> np.random.Generator:
    """A generator seeded by ``seed`` and ``parts`` only (a hash, so no process or order state enters)."""
    digest = hashlib.sha256("\x1f".join(map(str, (seed, *parts))).encode("utf-8")).digest()
    return np.random.default_rng(int.from_bytes(digest[:16], "little"))


def ablate_instruction(text: str, mode: str, episode_id: str, seed: int) -> str:
    """The instruction the model is shown: unchanged (``none``), ``""`` (``empty``) or its words reordered."""
    if mode == "none":
        return text
    if mode == "empty":
        return ""
    words = text.split()
    order = draw(seed, "language", episode_id).permutation(len(words))
    return " ".join(words[i] for i in order)


@dataclass(frozen=True)
class FrameBank:
    """Views of donor episodes for ``vision = shuffle``: ``frames[i]`` was seen in episode ``sources[i][0]``."""

    frames: tuple[np.ndarray, ...]  # (H, W, 3) uint8 each, the simulator's own size
    sources: tuple[tuple[str, str, int], ...]  # (episode id, scene id, view index 0..BANK_VIEWS-1)

    def pick(self, episode: Episode, step: int, view: int, seed: int) -> tuple[np.ndarray, str]:
        """The frame shown at ``step`` (``view``: 0 the main view, k the panorama's k-th) and its source name.

        Donors from another scene are preferred (a view of the same house would leak where the agent is), then
        any other episode.
        """
        eligible = [i for i, s in enumerate(self.sources) if s[1] != episode.scene_id]
        if not eligible:
            eligible = [i for i, s in enumerate(self.sources) if s[0] != episode.episode_id]
        index = eligible[int(draw(seed, "vision", episode.episode_id, step, view).integers(len(eligible)))]
        donor, _, donor_view = self.sources[index]
        return self.frames[index], f"{donor}/{donor_view}"


def choose_donors(episodes: Sequence[Episode], pool: int, seed: int) -> list[Episode]:
    """``pool`` episodes of the file, chosen by ``seed`` alone (a hash order of their ids)."""
    key = {e.episode_id: hashlib.sha256(f"{seed}\x1f{e.episode_id}".encode()).hexdigest() for e in episodes}
    unique = {e.episode_id: e for e in episodes}
    return sorted(unique.values(), key=lambda e: key[e.episode_id])[:pool]


def render_bank(simulator: Simulator, donors: Sequence[Episode], spec: AgentSpec) -> FrameBank:
    """Each donor's start view and its quarter turns, rendered by ``simulator`` (left reset on the last donor).

    Raises:
        PlugnavError: fewer than two donors could be rendered (a shuffled view needs another episode).
    """
    turns = max(1, round(90.0 / spec.turn_deg))
    frames: list[np.ndarray] = []
    sources: list[tuple[str, str, int]] = []
    for donor in donors:
        try:
            observation = simulator.reset(donor)
            views = [observation.rgb]
            for _ in range(BANK_VIEWS - 1):
                for _ in range(turns):
                    observation = simulator.step(Action.TURN_LEFT)
                views.append(observation.rgb)
        except (PlugnavError, OSError, RuntimeError, ValueError):
            continue  # a donor the backend cannot show is left out; the others suffice
        for k, view in enumerate(views):
            frames.append(np.array(view, dtype=np.uint8, copy=True))
            sources.append((donor.episode_id, donor.scene_id, k))
    if len({s[0] for s in sources}) < 2:
        raise PlugnavError(
            f"ablate.vision = shuffle: only {len({s[0] for s in sources})} donor episode(s) could be rendered; "
            "it needs an episode file with at least two episodes (raise ablate.pool or use another file)"
        )
    return FrameBank(tuple(frames), tuple(sources))


class AblatedAgent:
    """``core.Agent`` that shows ``inner`` an ablated instruction and ablated views (see the module docstring).

    Args:
        inner: the agent that decides.
        config: which ablation, and its seed.
        bank: donor views; required when ``config.vision == "shuffle"``.
    """

    def __init__(self, inner: Agent, config: AblationConfig, bank: FrameBank | None = None) -> None:
        if config.vision == "shuffle" and bank is None:
            raise ValueError("AblatedAgent: vision = shuffle needs a FrameBank")
        self.inner = inner
        self.config = config
        self.bank = bank
        self.requires = inner.requires
        self._episode: Episode | None = None
        self._step = 0
        self._shown_instruction = ""

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        c = self.config
        self._shown_instruction = ablate_instruction(episode.instruction_text, c.language, episode.episode_id, c.seed)
        self._episode = episode
        self._step = 0
        self.inner.reset(replace(episode, instruction_text=self._shown_instruction), spec, max_steps)

    def plan_step(self, observation: Observation) -> StepProgram:
        if self._episode is None:
            raise RuntimeError("AblatedAgent.reset must be called before the first step of an episode")
        step = self._step
        self._step += 1
        shown, source = self._view(observation.rgb, step, 0)
        panorama = tuple(replace(v, rgb=self._view(v.rgb, step, k + 1)[0]) for k, v in enumerate(observation.panorama))
        seen = replace(observation, rgb=shown, panorama=panorama) if self.config.vision != "none" else observation
        decision = yield from self.inner.plan_step(seen)
        note: dict[str, object] = {"vision": self.config.vision, "language": self.config.language}
        if source:
            note["frame"] = source
        if step == 0 and self.config.language != "none":
            note["instruction"] = self._shown_instruction
        pictures = dict(decision.pictures)
        if self.config.vision != "none" and SHOWN_PICTURE not in pictures:
            pictures[SHOWN_PICTURE] = shown
        return replace(decision, extras={**decision.extras, "ablation": note}, pictures=pictures)

    def _view(self, rgb: np.ndarray, step: int, view: int) -> tuple[np.ndarray, str]:
        """The view shown instead of ``rgb`` and where it came from (``""``: not from another episode)."""
        mode, episode = self.config.vision, self._episode
        assert episode is not None
        if mode == "none":
            return rgb, ""
        if mode == "blank":
            return np.zeros_like(rgb), ""
        if mode == "noise":
            rng = draw(self.config.seed, "noise", episode.episode_id, step, view)
            return rng.integers(0, 256, size=rgb.shape, dtype=np.uint8), ""
        assert self.bank is not None
        frame, source = self.bank.pick(episode, step, view, self.config.seed)
        if frame.shape != rgb.shape:
            raise PlugnavError(
                f"ablate.vision = shuffle: donor views are {frame.shape}, this observation is {rgb.shape}"
            )
        return frame, source


ABLATE_PARTS = ("vision", "language")


def ablate_overrides(items: Sequence[str]) -> dict[str, str]:
    """``["vision=shuffle", "language=empty"]`` (``--ablate``, repeatable) -> ``{"ablate.vision": "shuffle", ...}``.

    Raises:
        ConfigError: an item that is not ``vision=MODE`` or ``language=MODE``.
    """
    out: dict[str, str] = {}
    for item in items:
        part, sep, mode = item.partition("=")
        if not sep or part.strip() not in ABLATE_PARTS or not mode.strip():
            raise ConfigError(
                f"--ablate expects vision=blank|shuffle|noise or language=empty|shuffle (repeatable); got {item!r}"
            )
        out[f"ablate.{part.strip()}"] = mode.strip()
    return out
