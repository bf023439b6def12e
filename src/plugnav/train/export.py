"""``plugnav data export``: expert rollouts written as the conversations the agent itself would send.

The real strategy agent runs in the simulator; each of its model calls is answered by the expert (the
shortest-path follower) instead of a model, so every exported conversation is the agent's own prompt
(system prompt, history, frames as video or images) and the target is the expert's reply in the agent's
reply format, with a reflection written from the expert's state (:mod:`plugnav.train.narration`).

With ``dagger_rate`` P, each step follows another action with probability P: the current model's (asked the
agent's own conversation, ``dagger_model``) or a random moving one. The label stays the expert's action from
the state reached, so the data also shows how to recover from mistakes. The agent is told the action that
was carried out, so its history shows what happened, as at test time.

Output: a folder with ``data/episode-NNNNNN.parquet`` (one shard per episode, written atomically), the
manifest ``plugnav_export.json`` (format version, settings, configuration, prompt template hash, counts,
``complete``) and a dataset card ``README.md``. A rerun with the same arguments resumes: finished episodes
are skipped, and the same seed always gives the same rows.
"""

from __future__ import annotations

import json
import random
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from plugnav.agent.baselines import OracleAgent
from plugnav.agent.parsing import parse_reply, reply_schema
from plugnav.agent.prompt import template_hash
from plugnav.config import Config, to_dict
from plugnav.core import (
    MOVING_ACTIONS,
    Action,
    Agent,
    Completion,
    Episode,
    GenerationSettings,
    ModelCall,
    Simulator,
    VisionLanguageModel,
)
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.evaluation import DEFAULT_COMPONENTS, with_agent_requirements
from plugnav.eval.sources import load_episode_source
from plugnav.train.narration import narrate
from plugnav.train.rows import conversation_row, features

FORMAT_VERSION = 1
MANIFEST = "plugnav_export.json"
CARD = "README.md"
DATA_DIR = "data"
SUPPORTED_STRATEGIES = ("seed",)
"""Strategies whose expert exists here; the waypoint strategy's oracle chooser is not on this branch."""


@dataclass(frozen=True)
class ExportSettings:
    """What ``plugnav data export`` was asked for; a resumed export must be asked the same."""

    episodes: str  # an R2R VLN-CE file or embedded:SPLIT[:COUNT]
    strategy: str = "seed"  # the agent strategy whose prompts are exported
    limit: int = 0  # the first N episodes; 0 = all
    dagger_rate: float = 0.0  # chance per step of following a random moving action instead of the expert, [0, 1)
    seed: int = 0  # seeds the DAgger draws (per episode)
    dagger_model: str = ""  # a checkpoint whose action DAgger steps follow (through vlm.backend); "" = random

    def __post_init__(self) -> None:
        if self.strategy not in SUPPORTED_STRATEGIES:
            raise ConfigError(
                f"export.strategy: {self.strategy!r} has no expert here; supported: {', '.join(SUPPORTED_STRATEGIES)}"
                " (the waypoints strategy is not on this branch)"
            )
        if not 0.0 <= self.dagger_rate < 1.0:
            raise ConfigError(f"export.dagger_rate must be within [0, 1); got {self.dagger_rate}")
        if self.dagger_model and self.dagger_rate == 0.0:
            raise ConfigError("export.dagger_model needs a dagger_rate above 0 (the share of steps it drives)")
        if self.limit < 0:
            raise ConfigError(f"export.limit must be >= 0; got {self.limit}")


@dataclass(frozen=True)
class ExportResult:
    out_dir: Path
    episodes: int  # episodes in the export
    examples: int  # rows
    exported: int  # episodes written by this call (the rest were already there)


class ExpertModel:
    """Stands in for the model: answers each call with the reply it is told to give."""

    def __init__(self) -> None:
        self.reply = ""

    def generate(self, batch: Any, settings: GenerationSettings) -> list[Completion]:
        return [Completion(self.reply, 0.0) for _ in batch]


def reply_text(action: Action, reflection: str) -> str:
    """A reply in the agent's reply format (the schema's key order, as a constrained decoder writes it)."""
    return json.dumps({"action": action.value, "reflection": reflection}, ensure_ascii=False)


def export_dataset(
    settings: ExportSettings,
    config: Config,
    out_dir: str | Path,
    *,
    make_simulator: Callable[[Config], Simulator] | None = None,
    dagger_model: VisionLanguageModel | None = None,
    log: Callable[[str], None] = lambda line: None,
) -> ExportResult:
    """Roll out the expert on ``settings.episodes`` and write (or finish) the export in ``out_dir``.

    Args:
        settings: source, strategy, limit, DAgger rate and seed.
        config: the evaluation configuration the prompts must match (spec, agent, vlm backend, ``run.max_steps``).
        out_dir: the export folder.
        make_simulator: builds the simulator (default: the one ``config.sim`` names).
        dagger_model: the model DAgger steps ask (default: ``settings.dagger_model`` through ``config.vlm``).
        log: receives one line per episode written.

    Raises:
        ConfigError: ``out_dir`` holds an export of other settings or another format version.
    """
    config = with_agent_requirements(config)
    out = Path(out_dir)
    episodes = load_episode_source(settings.episodes, limit=settings.limit or None)
    if not episodes:
        raise ConfigError(f"{settings.episodes}: no episodes to export")
    manifest = _start_manifest(out, settings, config, episodes)
    if dagger_model is None and settings.dagger_model:
        from plugnav.vlm import make_vlm

        dagger_model = make_vlm(replace(config, vlm=replace(config.vlm, model=settings.dagger_model)))
    simulator = (make_simulator or DEFAULT_COMPONENTS.simulator)(config)
    expert_model = ExpertModel()
    try:
        agent = DEFAULT_COMPONENTS.agent(config, simulator, expert_model)
        manifest["visual_input"] = getattr(agent, "visual_input", None)
        expert = OracleAgent(simulator, stop_m=config.agent.oracle_stop_m)
        exported = 0
        for index, episode in enumerate(episodes):
            shard = out / DATA_DIR / f"episode-{index:06d}.parquet"
            if shard.exists():
                continue
            rows = list(_rollout(simulator, agent, expert, expert_model, dagger_model, episode, config, settings))
            _write_shard(rows, shard)
            exported += 1
            log(f"episode {episode.episode_id}: {len(rows)} examples ({index + 1}/{len(episodes)})")
    finally:
        simulator.close()
    return _finish(out, manifest, episodes, exported)


def _rollout(
    simulator: Simulator,
    agent: Agent,
    expert: OracleAgent,
    expert_model: ExpertModel,
    dagger_model: VisionLanguageModel | None,
    episode: Episode,
    config: Config,
    settings: ExportSettings,
) -> Iterator[dict[str, Any]]:
    """One episode's rows: at each step the agent's calls answered with the expert's reply."""
    rng = random.Random(f"{settings.seed}:{episode.episode_id}")  # str seeds hash stably across processes
    max_steps = config.run.max_steps
    observation = simulator.reset(episode)
    agent.reset(episode, simulator.spec, max_steps)
    expert.reset(episode, simulator.spec, max_steps)
    for step in range(1, max_steps + 1):
        label = expert.act(observation).action
        remaining = simulator.geodesic_distance(observation.position, episode.goal_position)
        reflection = narrate(
            episode, observation.position, remaining, label, max_chars=config.agent.reflection_max_chars
        )
        executed = label
        dagger = label is not Action.STOP and rng.random() < settings.dagger_rate
        if dagger and dagger_model is None:
            executed = rng.choice(MOVING_ACTIONS)
        target = reply_text(label, reflection)
        expert_model.reply = reply_text(executed, reflection)
        for k, call in enumerate(_calls(agent.plan_step(observation), expert_model)):
            if dagger and dagger_model is not None and k == 0:
                (completion,) = dagger_model.generate([call.messages], call.settings)
                executed = parse_reply(completion.text, fallback=config.agent.fallback_action).action
                expert_model.reply = reply_text(executed, reflection)
            row = conversation_row(call.messages, target)
            row.update(
                episode_id=episode.episode_id,
                scene_id=episode.scene_id,
                step=step,
                tag=call.tag,
                action=label.value,
                executed_action=executed.value,
            )
            yield row
        if executed is not label:
            expert.overridden(executed)
        if executed is Action.STOP:
            return
        observation = simulator.step(executed)


def _calls(program: Any, model: ExpertModel) -> Iterator[ModelCall]:
    """Every call a step program makes, each round answered by ``model``; the program runs to its decision."""
    try:
        calls = next(program)
        while True:
            yield from calls
            calls = program.send(model.generate([c.messages for c in calls], _ANY_SETTINGS))
    except StopIteration:
        return


_ANY_SETTINGS = GenerationSettings(max_new_tokens=1, temperature=0.0, json_schema=reply_schema())


def _write_shard(rows: list[dict[str, Any]], shard: Path) -> None:
    import datasets

    datasets.disable_progress_bars()  # one bar per shard of one episode is only noise
    shard.parent.mkdir(parents=True, exist_ok=True)
    partial = shard.with_name(shard.name + ".partial")
    datasets.Dataset.from_list(rows, features=features()).to_parquet(str(partial))
    partial.replace(shard)


def _settings_document(settings: ExportSettings, config: Config) -> dict[str, Any]:
    return {"settings": asdict(settings), "config": to_dict(config)}


def _start_manifest(out: Path, settings: ExportSettings, config: Config, episodes: list[Episode]) -> dict[str, Any]:
    wanted = _settings_document(settings, config)
    path = out / MANIFEST
    if path.exists():
        manifest = read_manifest(out, require_complete=False)
        have = {"settings": manifest.get("settings"), "config": manifest.get("config")}
        if have != json.loads(json.dumps(wanted)):
            raise ConfigError(
                f"{out}: holds an export made with other settings or configuration; use another --out, "
                "or the same arguments to resume it"
            )
        return manifest
    if out.exists() and any(out.iterdir()):
        raise ConfigError(f"{out}: exists and is not an export folder (no {MANIFEST}); use an empty or new --out")
    manifest = {
        "format_version": FORMAT_VERSION,
        **wanted,
        "strategy": settings.strategy,
        "prompt_template_hash": template_hash(config.agent),
        "planned_episodes": len(episodes),
        "complete": False,
    }
    out.mkdir(parents=True, exist_ok=True)
    _write_json(path, manifest)
    return manifest


def _finish(out: Path, manifest: dict[str, Any], episodes: list[Episode], exported: int) -> ExportResult:
    from datasets import Dataset

    shards = sorted((out / DATA_DIR).glob("episode-*.parquet"))
    actions: Counter[str] = Counter()
    examples = dagger_steps = 0
    for shard in shards:
        table = Dataset.from_parquet(str(shard), columns=["action", "executed_action"], keep_in_memory=True)
        examples += len(table)
        actions.update(table["action"])
        dagger_steps += sum(a != e for a, e in zip(table["action"], table["executed_action"], strict=True))
    manifest.update(
        complete=len(shards) == len(episodes),
        episodes=len(shards),
        examples=examples,
        dagger_steps=dagger_steps,
        label_actions=dict(sorted(actions.items())),
        scenes=sorted({e.scene_id for e in episodes}),
    )
    _write_json(out / MANIFEST, manifest)
    (out / CARD).write_text(dataset_card(manifest), encoding="utf-8")
    return ExportResult(out, len(shards), examples, exported)


def dataset_card(manifest: dict[str, Any]) -> str:
    """The export's ``README.md``: a Hugging Face dataset card with the source, strategy, template hash and counts."""
    settings = manifest["settings"]
    lines = [
        "---",
        "configs:",
        "- config_name: default",
        "  data_files: data/*.parquet",
        "task_categories:",
        "- image-text-to-text",
        "---",
        "# plugnav expert trajectories",
        "",
        "Conversations the plugnav agent sends at each step of an expert rollout, with the expert's reply as the",
        "assistant turn (`messages`, frames in `images`). Load with `datasets.load_dataset('parquet', "
        "data_files='data/*.parquet')` or train with `plugnav train sft --data DIR`.",
        "",
        "| field | value |",
        "|---|---|",
        f"| source episodes | `{settings['episodes']}` (limit {settings['limit'] or 'none'}) |",
        f"| strategy | `{manifest['strategy']}` |",
        f"| prompt template hash | `{manifest['prompt_template_hash']}` |",
        f"| visual input | {manifest.get('visual_input')} |",
        f"| step limit | {manifest['config']['run']['max_steps']} |",
        f"| DAgger rate | {settings['dagger_rate']} (seed {settings['seed']}) |",
        f"| episodes | {manifest.get('episodes')} of {manifest['planned_episodes']} |",
        f"| examples | {manifest.get('examples')} ({manifest.get('dagger_steps')} on DAgger steps) |",
        f"| label actions | {manifest.get('label_actions')} |",
        f"| scenes | {len(manifest.get('scenes', []))} |",
        f"| format version | {manifest['format_version']} |",
        "",
    ]
    return "\n".join(lines)


def read_manifest(out_dir: str | Path, *, require_complete: bool = True) -> dict[str, Any]:
    """The manifest of an export folder, checked: it exists, has this format version and (by default) is complete.

    Raises:
        PlugnavError: one line saying which of those fails.
    """
    out = Path(out_dir)
    path = out / MANIFEST
    if not out.is_dir():
        raise PlugnavError(f"{out}: no such export folder (write one with `plugnav data export`)")
    if not path.is_file():
        raise PlugnavError(f"{out}: not a plugnav export (no {MANIFEST}); write one with `plugnav data export`")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise PlugnavError(f"{path}: not valid JSON ({exc})") from None
    version = manifest.get("format_version") if isinstance(manifest, dict) else None
    if version != FORMAT_VERSION:
        raise PlugnavError(
            f"{out}: export format version {version!r}, this plugnav reads version {FORMAT_VERSION}; export it again"
        )
    shards = sorted((out / DATA_DIR).glob("episode-*.parquet"))
    if require_complete and not manifest.get("complete"):
        raise PlugnavError(
            f"{out}: half-written export ({len(shards)} of {manifest.get('planned_episodes')} episodes); "
            "rerun the same `plugnav data export` command to finish it"
        )
    if require_complete and not shards:
        raise PlugnavError(f"{out}: empty export (no {DATA_DIR}/episode-*.parquet shards)")
    return manifest


def shard_paths(out_dir: str | Path) -> list[Path]:
    """The export's data shards, in episode order."""
    return sorted((Path(out_dir) / DATA_DIR).glob("episode-*.parquet"))


def _write_json(path: Path, document: dict[str, Any]) -> None:
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(document, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    partial.replace(path)
