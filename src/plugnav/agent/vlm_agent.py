"""The VLM agent: history + prompt -> ``VisionLanguageModel`` -> parser -> ``Decision``.

A step is one :data:`~plugnav.core.StepProgram`: it renders the prompt and yields one ``decide`` call;
when the reply does not parse it yields a ``retry`` call (the bad reply and the reason appended to the
conversation), at most ``parse_retries`` times, then returns the decision (the fallback action when
no reply parsed). Every call's trace, failed replies included, is in ``Decision.calls``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from plugnav.agent.budget import (
    FRAME_MARKER_TOKENS,
    decision_text_tokens,
    image_tokens,
    look_around_views,
    verify_text_tokens,
    video_tokens,
)
from plugnav.agent.history import HistoryBuffer
from plugnav.agent.options import (
    LOOK_EVERY,
    LOOK_NEVER,
    VERIFY_TAG,
    LookAround,
    confirm_stop,
    render_option,
    resolve_look_around,
    strip_parts,
    verify_schema,
)
from plugnav.agent.parsing import normalize_action, parse_reply, reply_schema
from plugnav.agent.prompt import (
    PROMPT_ACTION_ORDER,
    PROMPTS_DIR,
    REQUIRED_TEMPLATES,
    RETRY_TEMPLATE,
    VISUAL_INPUTS,
    PromptBuilder,
    PromptState,
    language_name,
    load_templates,
)
from plugnav.agent.prompt import template_hash as seed_template_hash
from plugnav.agent.retry import ask_until_usable
from plugnav.config import AgentConfig, Config
from plugnav.core import (
    MOVING_ACTIONS,
    Action,
    AgentContext,
    AgentSpec,
    CallBudget,
    Decision,
    Episode,
    GenerationSettings,
    ImagePart,
    Message,
    ModelCall,
    Observation,
    StepProgram,
)
from plugnav.errors import ConfigError

VERIFY_ALTERNATIVES = tuple(a.value for a in PROMPT_ACTION_ORDER if a in MOVING_ACTIONS)
"""What a seed stop check may name instead of stopping, in the prompt's order."""


class VLMAgent:
    """``core.Agent`` backed by a frozen VLM (the seed strategy: one primitive action per decision).

    Args:
        config: the agent's settings (history window, frames, prompt, retries, fallback, ...).
        visual_input: ``"video"`` or ``"images"``, already resolved from ``"auto"``
            (``plugnav.agent.prompt.resolve_visual_input``).

    Raises:
        ConfigError: a bad setting, or a prompt template that does not render (at construction).
    """

    requires = frozenset({"rgb"})

    @classmethod
    def from_config(cls, config: Config, context: AgentContext) -> VLMAgent:
        if context.model is None:
            raise ConfigError("agent.kind = vlm needs a vision-language model (configure the vlm section)")
        return cls(config.agent, visual_input=context.visual_input)

    @classmethod
    def template_hash(cls, config: Config) -> str:
        """``core.HashesPrompts``: the fingerprint of the templates ``config.agent`` selects."""
        return seed_template_hash(config.agent)

    @classmethod
    def call_budget(cls, config: Config) -> CallBudget:
        """``core.StatesCallBudget``: a decision (the look-around strip, ``agent.frames`` frames, the re-asks) and,
        with ``agent.stop_votes`` > 1, a stop check (one frame). ``agent.visual_input = auto`` counts both modes."""
        agent = config.agent
        folder = load_templates(agent).folder

        def path(name: str):
            return folder / name if (folder / name).is_file() else PROMPTS_DIR / "default" / name

        look = resolve_look_around(agent.look_around, LOOK_NEVER)
        views = look_around_views(config, look)
        # A look-around clears the frame window: its decision shows the strip and the one frame after it.
        window = agent.frames if look != LOOK_EVERY else 1
        image = image_tokens(config)
        text = decision_text_tokens(config, [path(n) for n in REQUIRED_TEMPLATES], path(RETRY_TEMPLATE), views)
        budget = CallBudget(0, 0, 0)
        for mode in VISUAL_INPUTS if agent.visual_input == "auto" else (agent.visual_input,):
            if mode == "video":
                budget = budget.widest(
                    CallBudget(views, 1, text + views * image + video_tokens(config, window) + FRAME_MARKER_TOKENS)
                )
            else:
                images = max(views + 1, window) if views else window
                budget = budget.widest(CallBudget(images, 0, text + images * image))
        if agent.stop_votes > 1:
            budget = budget.widest(CallBudget(1, 0, verify_text_tokens(config) + image))
        return budget

    def __init__(self, config: AgentConfig, *, visual_input: str) -> None:
        if visual_input not in VISUAL_INPUTS:
            raise ConfigError(f"VLMAgent: visual_input must be video or images (resolve 'auto'); got {visual_input!r}")
        for name, low in (("frames", 1), ("history_window", 0), ("parse_retries", 0), ("max_new_tokens", 1)):
            if getattr(config, name) < low:
                raise ConfigError(f"agent.{name} must be >= {low}; got {getattr(config, name)}")
        load_templates(config)  # fail at start-up on a broken prompt, not at the first step
        self.config = config
        self.visual_input = visual_input
        self.settings = GenerationSettings(
            max_new_tokens=config.max_new_tokens,
            temperature=config.temperature,
            json_schema=reply_schema(config.reflection_max_chars) if config.structured_output else None,
        )
        self._builder: PromptBuilder | None = None
        self._history = HistoryBuffer()
        self._frames: deque[np.ndarray] = deque(maxlen=config.frames)  # oldest first
        self._instruction = ""
        self._language = ""
        self._max_steps = 0
        self._steps_done = 0
        self._look = LookAround(
            resolve_look_around(config.look_around, LOOK_NEVER), config.look_around_views, AgentSpec()
        )

    @property
    def history(self) -> HistoryBuffer:
        """This episode's decisions so far (read-only use)."""
        return self._history

    def reset(self, episode: Episode, spec: AgentSpec, max_steps: int) -> None:
        if self._builder is None or self._builder.spec != spec:
            self._builder = PromptBuilder(self.config, spec, visual_input=self.visual_input)
        self._history.reset()
        self._frames.clear()
        self._instruction = episode.instruction_text
        self._language = language_name(episode.language)
        self._max_steps = max_steps
        self._steps_done = 0
        self._look.reset(spec)

    def plan_step(self, observation: Observation) -> StepProgram:
        """Ask for an action on the latest frames; re-ask after an unusable reply; return the decision."""
        if self._builder is None:
            raise RuntimeError("VLMAgent.reset must be called before the first step of an episode")
        turn = self._look.turn(observation, self._steps_done)
        if turn is not None:
            self._frames.clear()  # the strip shows the circle; "the frame before the last action" is a decision's
            self._steps_done += 1
            return Decision(turn, extras={"decision": False, "look_around": True})
        views = self._look.take_views()
        self._frames.append(observation.rgb)
        frame_ids = tuple(range(self._steps_done + 1 - len(self._frames), self._steps_done + 1))
        state = PromptState(
            instruction=self._instruction,
            step=self._steps_done + 1,
            max_steps=self._max_steps,
            history=self._history.window(self.config.history_window),
            last=self._history.last(),
            language=self._language,
        )
        messages = self._builder.build(state, list(self._frames), frame_ids)
        if views:
            system, user = messages
            messages = [system, Message("user", (*strip_parts(views, self._builder.spec), *user.content))]
        builder = self._builder

        def retry(call: ModelCall, reply: str, error: str) -> ModelCall:
            return ModelCall(tuple(builder.retry(state, call.messages, reply, error)), self.settings, "retry")

        parsed, traces = yield from ask_until_usable(
            ModelCall(tuple(messages), self.settings, "decide"),
            lambda text: parse_reply(text, fallback=self.config.fallback_action),
            retry,
            self.config.parse_retries,
        )
        # The prompt promises the cap; a constrained decoder can overshoot it by a few replacement characters.
        reflection = parsed.reflection[: self.config.reflection_max_chars]
        action = parsed.action
        extras: dict[str, object] = {}
        if action is Action.STOP and self.config.stop_votes > 1:
            checked = yield from confirm_stop(
                self.config.stop_votes, lambda: self._verify_call(observation), _moving_action
            )
            traces.extend(checked.traces)
            extras.update(checked.extras())
            if checked.veto is not None and checked.veto.alternative is not None:
                action = checked.veto.alternative
        if views:
            extras["look_around_views"] = [v.label for v in views]
        self._history.append(state.step, action, reflection)
        self._steps_done += 1
        return Decision(action, reflection, calls=tuple(traces), extras=extras)

    def _verify_call(self, observation: Observation) -> ModelCall:
        moving = list(VERIFY_ALTERNATIVES)
        text = render_option(
            "verify_stop.j2",
            instruction=self._instruction,
            history=[f"step {e.step}: {e.action.value}" for e in self._history.window(self.config.history_window)],
            alternatives=moving,
            max_reflection_chars=self.config.reflection_max_chars,
        )
        schema = verify_schema(moving, self.config.reflection_max_chars) if self.config.structured_output else None
        settings = GenerationSettings(self.config.max_new_tokens, self.config.temperature, schema)
        message = Message("user", (text, ImagePart(observation.rgb, self._steps_done)))
        return ModelCall((message,), settings, VERIFY_TAG)


def _moving_action(value: object) -> Action | None:
    action = normalize_action(value)
    return action if action in MOVING_ACTIONS else None
