"""``--vlm random``: a blind baseline in any strategy's own action space, drawn from the reply schema.

It answers every call with a uniformly random value of the schema's first enumerated property: a moving
action for the seed strategy, an offered waypoint for the waypoints strategy. Where "stop" is allowed it
stops with probability ``agent.random_stop_prob`` per call (per step for the seed strategy, as the ``random``
agent does; per decision for waypoints), and it confirms every stop check (so ``agent.stop_votes`` never vetoes).
It never looks at a frame, so a strategy's number next to it says what seeing added beyond the action space
(the waypoints are drawn from depth, so a blind chooser among them already avoids walls).

The draw is seeded by ``agent.random_seed``, the conversation's text and its frames' pixels, so an answer does
not depend on batching, workers or resuming, and two episodes with the same instruction still differ.
"""

from __future__ import annotations

import hashlib
import json
import random
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from plugnav.config import Config
from plugnav.core import Completion, GenerationSettings, ImagePart, Message, VideoPart, render_messages
from plugnav.errors import ConfigError

STOP = "stop"


class RandomChooser:
    """``core.VisionLanguageModel``: a random allowed answer to each call; needs the reply schema."""

    prefers_visual_input = "images"

    def __init__(self, seed: int = 0, stop_prob: float = 0.02) -> None:
        if not 0.0 <= stop_prob <= 1.0:
            raise ConfigError(f"agent.random_stop_prob must be within [0, 1]; got {stop_prob}")
        self.seed = seed
        self.stop_prob = stop_prob

    @classmethod
    def from_config(cls, config: Config) -> RandomChooser:
        if not config.agent.structured_output:
            raise ConfigError("--vlm random draws from the reply schema: it needs agent.structured_output = true")
        return cls(seed=config.agent.random_seed, stop_prob=config.agent.random_stop_prob)

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        """One answer per conversation; a call without a schema gets an empty reply (nothing to draw from)."""
        schema = settings.json_schema
        return [Completion(self._answer(conversation, schema) if schema else "", 0.0) for conversation in batch]

    def _answer(self, conversation: Sequence[Message], schema: Mapping[str, Any]) -> str:
        rng = random.Random(f"{self.seed}:{render_messages(conversation)}:{_pixels_digest(conversation)}")
        reply: dict[str, Any] = {}
        drawn = False
        for name, spec in schema.get("properties", {}).items():
            if "enum" in spec:
                if not spec["enum"]:
                    raise ConfigError(f"--vlm random: the reply schema's {name!r} allows no value")
                reply[name] = self._draw(list(spec["enum"]), rng) if not drawn else spec["enum"][0]
                drawn = True
            elif spec.get("type") == "boolean":
                reply[name] = True
            elif spec.get("type") == "string":
                reply[name] = ""
            else:
                raise ConfigError(
                    f"--vlm random: cannot answer the reply schema's {name!r} ({spec.get('type')!r}); "
                    "it answers enums, booleans and strings"
                )
        return json.dumps(reply)

    def _draw(self, values: list[Any], rng: random.Random) -> Any:
        moving = [v for v in values if v != STOP]
        if not moving or (STOP in values and rng.random() < self.stop_prob):
            return STOP
        return rng.choice(moving)


def _pixels_digest(conversation: Sequence[Message]) -> str:
    digest = hashlib.blake2b(digest_size=8)
    for message in conversation:
        for part in message.content:
            if isinstance(part, ImagePart):
                digest.update(np.ascontiguousarray(part.image).tobytes())
            elif isinstance(part, VideoPart):
                for frame in part.frames:
                    digest.update(np.ascontiguousarray(frame).tobytes())
    return digest.hexdigest()
