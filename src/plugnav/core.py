"""The seams of plugnav: value types, the three Protocols, and Habitat's conventions.

Everything else in the package is a backend, a consumer or a helper of what is here.

Conventions (Habitat's, used everywhere):
    * positions are metres, ``y`` is up, an agent with yaw 0 looks along ``-Z``;
    * a rotation is a unit quaternion ``(x, y, z, w)``; an agent turns about ``+y`` only;
    * ``heading_rad`` is that yaw: a left turn adds to it; the forward vector is
      ``(-sin(yaw), 0, -cos(yaw))``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from plugnav.knobs import knob

Point = tuple[float, float, float]
"""A position in metres, Habitat convention (y up, -Z forward)."""

Quaternion = tuple[float, float, float, float]
"""A rotation as ``(x, y, z, w)``, the order of Habitat's episode files."""


class Action(str, Enum):
    """The four actions of R2R VLN-CE, with Habitat's names and integer ids."""

    STOP = "stop"
    MOVE_FORWARD = "move_forward"
    TURN_LEFT = "turn_left"
    TURN_RIGHT = "turn_right"

    @property
    def habitat_id(self) -> int:
        """Habitat's action id: STOP=0, MOVE_FORWARD=1, TURN_LEFT=2, TURN_RIGHT=3."""
        return _HABITAT_IDS[self]

    @classmethod
    def from_habitat_id(cls, action_id: int) -> Action:
        for action, known in _HABITAT_IDS.items():
            if known == action_id:
                return action
        raise ValueError(f"no action has Habitat id {action_id!r}; expected 0, 1, 2 or 3")


_HABITAT_IDS = {Action.STOP: 0, Action.MOVE_FORWARD: 1, Action.TURN_LEFT: 2, Action.TURN_RIGHT: 3}

MOVING_ACTIONS: tuple[Action, ...] = (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT)


@dataclass(frozen=True)
class AgentSpec:
    """The embodiment: what the prompt tells the model and what the simulator enforces."""

    forward_step_m: float = knob(0.25, "metres per MOVE_FORWARD (VLN-CE's)", range=(1e-3, None))
    turn_deg: float = knob(15.0, "degrees per TURN_LEFT / TURN_RIGHT (VLN-CE's)", range=(1e-3, 180.0))
    hfov_deg: float = knob(
        90.0,
        "horizontal field of view of the RGB sensor, degrees (VLN-CE's; Duan and Tang used 120)",
        range=(1.0, 179.0),
    )
    width: int = knob(256, "RGB width in pixels", range=(1, None))
    height: int = knob(256, "RGB height in pixels", range=(1, None))
    radius_m: float = knob(0.1, "agent radius used for collisions, metres (VLN-CE's)", range=(0.0, None))
    camera_height_m: float = knob(1.25, "sensor height above the floor, metres (VLN-CE's)", range=(0.0, None))
    agent_height_m: float = knob(1.5, "agent (cylinder) height, metres (VLN-CE's)", range=(0.0, None))
    # 12 is the panoramic R2R-CE setting of ETPNav and BEVBert.
    panorama_views: int = knob(
        0,
        "extra views rendered at the agent's pose without turning, evenly spaced around it (12 = every 30 degrees); "
        "0 = the single forward camera",
        range=(0, 36),
    )


@dataclass(frozen=True)
class Episode:
    """One R2R VLN-CE episode; field names follow the dataset files."""

    episode_id: str
    scene_id: str  # e.g. "mp3d/<scan>/<scan>.glb", or "house/<seed>" for the embedded houses
    instruction_text: str
    start_position: Point
    start_rotation: Quaternion  # x, y, z, w
    goal_position: Point
    success_distance: float = 3.0  # metres; the goal's "radius" in the files
    reference_path: tuple[Point, ...] = ()  # sparse waypoints, start first
    gt_locations: tuple[Point, ...] = ()  # dense ground-truth path (~0.25 m spacing) for nDTW
    geodesic_distance: float | None = None  # start -> goal, as stored in the file's info
    trajectory_id: int | None = None
    instruction_tokens: tuple[int, ...] = ()
    has_goal: bool = True  # False for test-split episodes (no goal in the file): goal_position is then the start
    instruction_id: str | None = None  # RxR-CE: the instruction's id (its leaderboard key)
    language: str | None = None  # RxR-CE: the instruction's language (en-US, en-IN, hi-IN, te-IN)


@dataclass(frozen=True, eq=False)
class Observation:
    """What the agent perceives after a reset or a step."""

    rgb: np.ndarray  # (H, W, 3) uint8
    position: Point  # metres, Habitat convention
    heading_rad: float  # yaw about +y; 0 looks along -Z, a left turn adds
    depth: np.ndarray | None = None  # (H, W) float32 metres, where the backend renders it
    collided: bool = False  # the last move_forward was blocked (and slid, or did not move)
    panorama: tuple[PanoramaView, ...] = ()  # spec.panorama_views extra views at this pose, left to right around


@dataclass(frozen=True, eq=False)
class PanoramaView:
    """One view of a panorama: the camera turned ``yaw_offset_rad`` from the agent's heading (left adds)."""

    yaw_offset_rad: float  # relative to ``Observation.heading_rad``; view k of n is at ``2 pi k / n``
    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray | None = None  # (H, W) float32 metres, where depth is rendered


class Simulator(Protocol):
    """A 3D world the agent moves in. ``sim/check.py`` checks that a backend keeps this contract."""

    spec: AgentSpec

    def reset(self, episode: Episode) -> Observation:
        """Load the episode's scene if needed and place the agent at its start pose."""
        ...

    def step(self, action: Action) -> Observation:
        """Apply a moving action; never called with ``Action.STOP``."""
        ...

    def geodesic_distance(self, a: Point, b: Point) -> float:
        """Shortest walkable distance in metres in the current scene; ``inf`` when unreachable."""
        ...

    def shortest_path(self, a: Point, b: Point) -> list[Point]:
        """Waypoints from ``a`` to ``b`` (both included) in the current scene; ``[]`` when unreachable."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class ReportsBackendMetrics(Protocol):
    """A simulator that also scores episodes itself (habitat-lab), so runs can show both side by side."""

    def backend_metrics(self, *, stopped: bool) -> dict[str, float]:
        """The backend's own measures of the episode just run (e.g. distance_to_goal, success, spl)."""
        ...


@runtime_checkable
class DrawsTopDownMap(Protocol):
    """A simulator that can draw the current episode's scene from above, for the report."""

    def top_down_map(self, episode: Episode, size: int) -> TopDownMap:
        """The scene of ``episode`` seen from above, with the transform from world to pixel coordinates."""
        ...


@dataclass(frozen=True, eq=False)
class TopDownMap:
    """A picture of a scene from above and how world positions land on it: ``px = (x - x0) * scale``."""

    image: np.ndarray  # (H, W, 3) uint8
    scale: float  # pixels per metre
    origin_x: float  # world x (metres) at pixel column 0
    origin_z: float  # world z (metres) at pixel row 0
    path_color: tuple[int, int, int] = (255, 140, 0)  # RGB the map's legend gives the agent's path

    def to_pixel(self, point: Point) -> tuple[float, float]:
        """Pixel (column, row) of a world position."""
        return ((point[0] - self.origin_x) * self.scale, (point[2] - self.origin_z) * self.scale)


@dataclass(frozen=True, eq=False)
class ImagePart:
    image: np.ndarray  # (H, W, 3) uint8
    frame: int | None = None  # index of the frame in the episode (0 = the start), when it is one of the agent's


@dataclass(frozen=True, eq=False)
class VideoPart:
    frames: tuple[np.ndarray, ...]  # each (H, W, 3) uint8, oldest first
    frame_ids: tuple[int, ...] = ()  # the frames' indices in the episode, when they are the agent's


ContentPart = str | ImagePart | VideoPart


@dataclass(frozen=True, eq=False)
class Message:
    role: Literal["system", "user", "assistant"]
    content: tuple[ContentPart, ...]


@dataclass(frozen=True)
class Completion:
    text: str
    latency_s: float  # seconds this completion took (a padded batch shares one time; a server reports per request)
    prompt_tokens: int | None = None
    completion_tokens: int | None = None


@dataclass(frozen=True)
class GenerationSettings:
    """How to decode one call. Calls with equal settings can share one ``generate`` batch."""

    max_new_tokens: int  # completion budget, >= 1
    temperature: float  # 0 = greedy, >= 0
    json_schema: Mapping[str, Any] | None = None  # constrain the reply to this JSON schema where the backend can
    seed: int | None = None  # sampling seed when temperature > 0; a backend that cannot seed says so once

    def __post_init__(self) -> None:
        if self.max_new_tokens < 1:
            raise ValueError(f"GenerationSettings.max_new_tokens must be >= 1; got {self.max_new_tokens}")
        if not self.temperature >= 0.0:
            raise ValueError(f"GenerationSettings.temperature must be >= 0; got {self.temperature}")

    def batch_key(self) -> tuple[int, float, str, int | None]:
        """A hashable key: calls whose keys are equal go to the model in one batch."""
        schema = json.dumps(self.json_schema, sort_keys=True) if self.json_schema is not None else ""
        return (self.max_new_tokens, self.temperature, schema, self.seed)


class VisionLanguageModel(Protocol):
    """A chat VLM. ``generate`` takes a batch so that backends which can batch do."""

    def generate(self, batch: Sequence[Sequence[Message]], settings: GenerationSettings) -> list[Completion]:
        """One completion per conversation, in order."""
        ...


@runtime_checkable
class HashesPrompts(Protocol):
    """A strategy class that fingerprints the prompt templates a configuration selects (a checkpoint records it)."""

    def template_hash(self, config: Any) -> str:
        """A short hex digest that changes whenever a template the strategy would render changes."""
        ...


@dataclass(frozen=True)
class CallBudget:
    """The most one model call of a strategy can send under a configuration: what a server must be started for.

    A server refuses a prompt over its limits (vLLM: ``--limit-mm-per-prompt``, ``--max-model-len``), so a
    strategy states these bounds and ``plugnav vlm serve-args`` turns them into the server's flags.
    """

    images: int  # image parts in one call's messages, at most
    videos: int  # video parts in one call's messages, at most
    prompt_tokens: int  # upper bound on one call's prompt tokens, text and frames (byte-level BPE, Qwen2.5-VL frames)

    def widest(self, other: CallBudget) -> CallBudget:
        """Each bound the larger of the two (calls of several kinds, or several configurations)."""
        return CallBudget(
            max(self.images, other.images), max(self.videos, other.videos), max(self.prompt_tokens, other.prompt_tokens)
        )


@runtime_checkable
class StatesCallBudget(Protocol):
    """A strategy class that states its per-call budget under a configuration (a classmethod on the class)."""

    def call_budget(self, config: Any) -> CallBudget:
        """The bounds over every call the strategy can make under ``config`` (a ``plugnav.config.Config``)."""
        ...


@runtime_checkable
class PrefersVisualInput(Protocol):
    """A model backend that says how frames are cheapest for it: ``"video"`` or ``"images"``."""

    @property
    def prefers_visual_input(self) -> str: ...


@runtime_checkable
class Closeable(Protocol):
    """A backend that holds resources (a server, a GL context, worker processes) until closed."""

    def close(self) -> None: ...


@runtime_checkable
class ReportsStructuredOutput(Protocol):
    """A model backend that knows whether its server honoured the JSON schema (some reject or ignore it)."""

    @property
    def structured_output_degraded(self) -> bool:
        """True once the server rejected the schema and replies went on unconstrained."""
        ...


@dataclass(frozen=True)
class ModelCall:
    """One conversation an agent wants answered, with how to decode it and what it is for."""

    messages: tuple[Message, ...]
    settings: GenerationSettings
    tag: str  # the call's purpose: "decide", "retry", "verify_stop", "describe", ...


@runtime_checkable
class AnswersCalls(Protocol):
    """A model that answers whole calls, not bare conversations, because it needs each call's ``tag``.

    The export's expert is one: it answers a stop check (``verify_stop``) otherwise than a decision. The
    evaluation driver hands such a model each round's calls in the order the agents yielded them, slot by slot,
    whatever their settings; every other model gets ``VisionLanguageModel.generate`` batches.
    """

    def answer(self, calls: Sequence[ModelCall]) -> list[Completion]:
        """One completion per call, in order."""
        ...


@dataclass(frozen=True)
class CallTrace:
    """What one model call sent and got back, as a run record keeps it (no pixels: frames by index)."""

    tag: str
    prompt: str  # every message as text, each image or video part replaced by the episode frames it showed
    reply: str  # the model's text, untrusted
    prompt_tokens: int | None = None
    completion_tokens: int | None = None
    latency_s: float = 0.0
    parse_error: str | None = None  # why the reply could not be used, when it could not


def trace_call(call: ModelCall, completion: Completion, *, parse_error: str | None = None) -> CallTrace:
    """The trace of ``call`` answered by ``completion``."""
    return CallTrace(
        tag=call.tag,
        prompt=render_messages(call.messages),
        reply=completion.text,
        prompt_tokens=completion.prompt_tokens,
        completion_tokens=completion.completion_tokens,
        latency_s=completion.latency_s,
        parse_error=parse_error,
    )


def render_messages(messages: Sequence[Message]) -> str:
    """A conversation as plain text; frames become placeholders.

    A part that carries its episode frame indices shows them (``<video frames 3,4>``, ``<image frame 4>``),
    so a record can be matched with ``frames/<episode>/<index>.jpg``; other parts show their shape
    (``<video:2 frames>``, ``<image 256x256>``).
    """
    blocks: list[str] = []
    for message in messages:
        lines = [f"=== {message.role} ==="]
        for part in message.content:
            if isinstance(part, str):
                lines.append(part)
            elif isinstance(part, VideoPart):
                if part.frame_ids:
                    lines.append(f"<video frames {','.join(map(str, part.frame_ids))}>")
                else:
                    lines.append(f"<video:{len(part.frames)} frames>")
            elif part.frame is not None:
                lines.append(f"<image frame {part.frame}>")
            else:
                height, width = part.image.shape[:2]
                lines.append(f"<image {width}x{height}>")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks) + "\n"


JSON = Any
"""A value that ``json.dumps`` writes as it is: None, bool, int, float, str, lists and str-keyed dicts of them."""


@dataclass(frozen=True)
class Decision:
    """An agent's choice for one step, with every model call that led to it."""

    action: Action
    reflection: str = ""
    calls: tuple[CallTrace, ...] = ()  # in the order they were made; failed replies included
    extras: Mapping[str, JSON] = field(default_factory=dict)  # what the strategy wants kept (a chosen waypoint, ...)
    # Pictures the run folder keeps beside the step's frame, by name (the annotated view the model saw); no JSON.
    pictures: Mapping[str, np.ndarray] = field(default_factory=dict, compare=False)

    @property
    def parse_error(self) -> str | None:
        """Why the last reply could not be used (the action is then the fallback); ``None`` otherwise."""
        return self.calls[-1].parse_error if self.calls else None


StepProgram = Generator[list[ModelCall], list[Completion], Decision]
"""One step of an agent: yields rounds of model calls (0..n rounds, each any number of calls), receives
each round's completions in the same order, and returns the step's :class:`Decision`."""


def panorama_yaw_offsets(views: int) -> tuple[float, ...]:
    """Yaw offsets (radians, left adds) of ``views`` panorama views evenly spaced around the agent, 0 first."""
    return tuple(2.0 * math.pi * k / views for k in range(views))


def decided(decision: Decision) -> StepProgram:
    """A step program that makes no model call: for baselines and for steps of a plan being played out."""
    return decision
    yield []  # unreachable; makes this function a generator


@dataclass(frozen=True)
class AgentContext:
    """What a run hands an agent class's ``from_config`` besides the configuration."""

    model: VisionLanguageModel | None = None  # the run's VLM; None when the agent kind needs none
    simulator: Simulator | None = None  # the slot's simulator (the oracles read its shortest paths)
    visual_input: str = "images"  # "video" or "images": how frames reach this model, resolved from "auto"


class Agent(Protocol):
    """Decides one step at a time. A step is a :data:`StepProgram`, so one driver serves every agent."""

    # What each observation must carry: "rgb", "depth", "panorama". An agent that reads a frame names it: one that
    # names none steps undrawn (black frames) where the run keeps no frames (sim.render = auto).
    requires: frozenset[str]

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        """Start an episode; ``max_steps`` is the runner's step budget (the prompt states it)."""
        ...

    def plan_step(self, observation: Observation) -> StepProgram:
        """The program of one step on ``observation``; the driver runs it to its ``Decision``."""
        ...
