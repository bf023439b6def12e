"""``plugnav data export``: expert rollouts written as the conversations the agent itself would send.

The real strategy agent runs in the simulator; each of its model calls is answered by the strategy's expert
(:mod:`plugnav.train.experts`: the shortest-path follower for ``seed``, the waypoints oracle chooser for
``waypoints``) instead of a model, so every exported conversation is the agent's own prompt (system prompt,
history, frames as video or images, numbered waypoints) and the target is the expert's reply in the agent's
reply format, with a reflection written from the expert's state (:mod:`plugnav.train.narration`). Steps
with no call (a waypoint plan being walked, looking around) write no row; a stop check (``verify_stop``)
writes one, answered with the verdict the expert's label implies.

With ``dagger_rate`` P, each decision follows another answer with probability P: the current model's (asked
the agent's own conversation, ``dagger_model``) or a random one among those offered (never stop). The label
stays the expert's from the state reached, so the data also shows how to recover from mistakes. The agent
is given the answer that was carried out, so its history shows what happened, as at test time.

Output: a folder with ``data/episode-NNNNNN.parquet`` (one shard per episode, written atomically), the
manifest ``plugnav_export.json`` (format version, settings, configuration, prompt template hash, counts,
where each expert rollout ended, ``complete``) and a dataset card ``README.md``. A rerun with the same
arguments resumes: finished episodes are skipped, and the same seed always gives the same rows.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from plugnav.agent.options import VERIFY_TAG
from plugnav.config import Config, diff_configs, flatten, to_dict
from plugnav.core import Episode, Simulator, VisionLanguageModel
from plugnav.errors import ConfigError, PlugnavError
from plugnav.eval.components import DEFAULT_COMPONENTS, make_model, with_agent_requirements
from plugnav.eval.driver import drive_one
from plugnav.eval.run_folder import config_changes
from plugnav.eval.runner import EpisodeRun, Slot
from plugnav.eval.selection import load_episode_source
from plugnav.folders import EXPORT, claim_output, folder_kind, read_json_file
from plugnav.scoring.records import END_ERROR, END_STOPPED
from plugnav.tables import EXPERTS, resolve
from plugnav.train.expert_answers import ExpertAnswers
from plugnav.train.experts import Expert
from plugnav.train.rows import conversation_row, features, quiet_datasets
from plugnav.vlm.checkpoint_note import dagger_model_warnings, prompt_template_hash

FORMAT_VERSION = 2
"""2 added the ``label`` and ``executed_label`` columns and the manifest's ``outcomes``."""
READABLE_VERSIONS = (1, 2)  # training reads both; only this version's exports resume
MANIFEST = "plugnav_export.json"
CARD = "README.md"
DATA_DIR = "data"


@dataclass(frozen=True)
class ExportSettings:
    """What ``plugnav data export`` was asked for; a resumed export must be asked the same."""

    episodes: str  # an R2R VLN-CE file or embedded:SPLIT[:COUNT]
    strategy: str = (
        "seed"  # the agent strategy whose prompts are exported, and whose expert labels them: seed|waypoints
    )
    limit: int = 0  # the first N episodes; 0 = all
    dagger_rate: float = 0.0  # chance per decision of following another answer than the expert's, [0, 1)
    seed: int = 0  # seeds the DAgger draws (per episode), >= 0
    dagger_model: str = ""  # a checkpoint whose answer DAgger decisions follow (through vlm.backend); "" = random

    def __post_init__(self) -> None:
        if self.strategy not in EXPERTS:
            raise ConfigError(
                f"export.strategy: {self.strategy!r} has no expert to label it; known: {', '.join(EXPERTS)}"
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


@dataclass(frozen=True)
class Outcome:
    """Where one rollout ended (kept in the manifest per episode)."""

    steps: int
    stopped: bool  # ended by stop, not by the step limit
    distance_m: float | None  # geodesic distance to the goal at the end; None where it is unreachable
    success: bool  # stopped within the episode's success distance, as the evaluation scores it


@quiet_datasets()
def export_dataset(
    settings: ExportSettings,
    config: Config,
    out_dir: str | Path,
    *,
    make_simulator: Callable[[Config], Simulator] | None = None,
    dagger_model: VisionLanguageModel | None = None,
    log: Callable[[str], None] = lambda line: None,
    force: bool = False,
) -> ExportResult:
    """Roll out the expert on ``settings.episodes`` and write (or finish) the export in ``out_dir``.

    Args:
        settings: source, strategy, limit, DAgger rate and seed.
        config: the evaluation configuration the prompts must match (spec, agent, vlm backend, ``run.max_steps``).
        out_dir: the export folder.
        make_simulator: builds the simulator (default: the one ``config.sim`` names).
        dagger_model: the model DAgger steps ask (default: ``settings.dagger_model`` through ``config.vlm``).
        log: receives one line per episode written.
        force: replace an export already in ``out_dir`` (never a folder of another kind).

    Raises:
        ConfigError: ``out_dir`` holds an export of other settings or another format version.
    """
    config = with_agent_requirements(replace(config, agent=replace(config.agent, strategy=settings.strategy)))
    out = Path(out_dir)
    episodes = load_episode_source(settings.episodes, limit=settings.limit or None)
    if not episodes:
        raise ConfigError(f"{settings.episodes}: no episodes to export")
    if settings.dagger_model and dagger_model is None and config.vlm.backend == "hf":
        from plugnav.vlm.model_source import resolve_model_source

        resolve_model_source(settings.dagger_model, key="--dagger-model")
    manifest = _start_manifest(out, settings, config, episodes, force=force)
    warnings = dagger_model_warnings(settings.dagger_model, settings.strategy) if settings.dagger_model else []
    for warning in warnings:
        logging.getLogger(__name__).warning("%s", warning)
    manifest["warnings"] = warnings
    if dagger_model is None and settings.dagger_model:
        dagger_model = make_model(replace(config, vlm=replace(config.vlm, model=settings.dagger_model)))
    simulator = (make_simulator or DEFAULT_COMPONENTS.simulator)(config)
    try:
        expert: Expert = resolve(EXPERTS, settings.strategy, key="export.strategy").from_config(config, simulator)
        answers = ExpertAnswers(expert, settings.dagger_rate, dagger_model)
        agent = DEFAULT_COMPONENTS.agent(config, simulator, answers)
        manifest["visual_input"] = getattr(agent, "visual_input", None)
        outcomes = manifest.setdefault("outcomes", {})
        listed = manifest.get("shards")  # None: an export written before shards were listed
        exported = 0
        for index, episode in enumerate(episodes):
            shard = out / DATA_DIR / f"episode-{index:06d}.parquet"
            if shard.exists() and (listed is None or shard.name in listed):
                continue
            rows, outcome = _rollout(Slot(simulator, agent), answers, episode, config, settings.seed)
            outcomes[episode.episode_id] = asdict(outcome)  # before the shard: a shard never lacks its outcome
            _write_json(out / MANIFEST, manifest)
            _write_shard(rows, shard)
            if listed is not None:
                listed[shard.name] = {"rows": len(rows), "sha256": file_sha256(shard)}
            _write_json(out / MANIFEST, manifest)  # after the shard: a shard it does not list is written again
            exported += 1
            ended = "stopped" if outcome.stopped else "step limit"
            where = "unreachable" if outcome.distance_m is None else f"{outcome.distance_m:.2f} m from the goal"
            log(
                f"episode {episode.episode_id}: {len(rows)} examples, {outcome.steps} steps, {ended} {where}"
                f"{', success' if outcome.success else ''} ({index + 1}/{len(episodes)})"
            )
    finally:
        simulator.close()
    return _finish(out, manifest, episodes, exported)


def _rollout(
    slot: Slot, answers: ExpertAnswers, episode: Episode, config: Config, seed: int
) -> tuple[list[dict[str, Any]], Outcome]:
    """One episode's rows (a row per model call, answered by the expert) and where the rollout ended.

    The episode runs as an evaluation's does (:class:`~plugnav.eval.runner.EpisodeRun`, its steps decided by
    :func:`~plugnav.eval.driver.drive_one`), the expert answering as the model; ``run.stop_on_success`` does
    not apply, since the expert's own stop is what the data must show.
    """
    run = EpisodeRun(slot, episode, replace(config.run, stop_on_success=False))
    answers.reset(episode, slot.simulator.spec, config.run.max_steps, seed)
    rows: list[dict[str, Any]] = []
    while not run.done:
        observation = run.observation
        assert observation is not None  # a running episode has one
        answers.start_step(observation)
        decision = drive_one(answers, slot.agent.plan_step(observation))
        for call, answer in answers.answered:
            if not answer.keep:
                continue
            row = conversation_row(call.messages, answer.target)
            row.update(
                episode_id=episode.episode_id,
                scene_id=episode.scene_id,
                step=run.steps + 1,
                tag=call.tag,
                action=answer.label.action.value,
                executed_action=decision.action.value,
                label=answer.value,
                executed_label=answer.executed,
            )
            rows.append(row)
        answers.carried_out(observation, decision)
        run.apply(decision)
    if run.end_reason == END_ERROR:
        raise PlugnavError(f"episode {episode.episode_id}: {run.error}")
    distance = run.distances[-1] if run.distances else None
    stopped = run.end_reason == END_STOPPED
    success = stopped and distance is not None and distance < episode.success_distance
    return rows, Outcome(run.steps, stopped, None if distance is None else round(distance, 4), success)


def _write_shard(rows: list[dict[str, Any]], shard: Path) -> None:
    import datasets

    shard.parent.mkdir(parents=True, exist_ok=True)
    partial = shard.with_name(shard.name + ".partial")
    datasets.Dataset.from_list(rows, features=features()).to_parquet(str(partial))
    partial.replace(shard)


def _settings_document(settings: ExportSettings, config: Config) -> dict[str, Any]:
    return {"settings": asdict(settings), "config": to_dict(config)}


def _start_manifest(
    out: Path, settings: ExportSettings, config: Config, episodes: list[Episode], *, force: bool = False
) -> dict[str, Any]:
    """The manifest to fill: a resumed export's (checked), or a new one in a claimed folder.

    An export whose folder holds no shard yet (a start that failed) takes the new settings; a larger ``limit``
    (or 0, all) extends an export, as a larger ``run.limit`` extends a run. The configurations are compared as a
    run folder's are (:func:`~plugnav.eval.run_folder.config_changes`: execution keys may differ, and so may a key
    the manifest's plugnav did not have, at its default now).
    """
    wanted = json.loads(json.dumps(_settings_document(settings, config)))
    path = out / MANIFEST
    if not force and folder_kind(out) == EXPORT and path.exists() and shard_paths(out):
        manifest = read_manifest(out, require_complete=False)
        if manifest["format_version"] != FORMAT_VERSION:
            raise ConfigError(
                f"{out}: an export of format version {manifest['format_version']} (an older plugnav); it trains as "
                f"it is, but only version {FORMAT_VERSION} exports resume: export again to a new --out"
            )
        have = flatten({"settings": manifest.get("settings") or {}, "config": manifest.get("config") or {}})
        new = flatten(wanted)
        differing = [f"config.{k}" for k in config_changes(manifest.get("config") or {}, wanted["config"])]
        differing += diff_configs({"settings": manifest.get("settings") or {}}, {"settings": wanted["settings"]})
        old_limit = int(have.get("settings.limit") or 0)
        if differing == ["settings.limit"] and old_limit != 0 and (settings.limit == 0 or settings.limit > old_limit):
            differing = []  # a larger --limit: the folder's episodes are the first ones of the longer list
        if differing:
            changes = "; ".join(f"{k}: {have.get(k)!r} in the folder, {new.get(k)!r} now" for k in differing)
            raise ConfigError(
                f"{out}: holds an export made with other settings ({len(differing)} differ: {changes}); repeat "
                "them to resume, pass --force to replace it, or use another --out"
            )
        manifest.update(wanted, planned_episodes=len(episodes), complete=False)
        _write_json(path, manifest)
        return manifest
    claim_output(out, EXPORT, force=force)
    manifest = {
        "format_version": FORMAT_VERSION,
        **wanted,
        "strategy": settings.strategy,
        "prompt_template_hash": prompt_template_hash(config),
        "planned_episodes": len(episodes),
        "complete": False,
        "shards": {},
    }
    return manifest


def _finish(out: Path, manifest: dict[str, Any], episodes: list[Episode], exported: int) -> ExportResult:
    from datasets import Dataset

    shards = sorted((out / DATA_DIR).glob("episode-*.parquet"))
    actions: Counter[str] = Counter()
    tags: Counter[str] = Counter()
    examples = dagger_steps = 0
    columns = ["action", "tag", "label", "executed_label"]
    for shard in shards:
        table = Dataset.from_parquet(str(shard), columns=columns, keep_in_memory=True)
        examples += len(table)
        actions.update(a for a, tag in zip(table["action"], table["tag"], strict=True) if tag != VERIFY_TAG)
        tags.update(table["tag"])
        dagger_steps += sum(a != e for a, e in zip(table["label"], table["executed_label"], strict=True))
    outcomes = manifest.get("outcomes", {})
    numbers = (int(shard.stem.split("-")[1]) for shard in shards)
    present = {episodes[n].episode_id for n in numbers if n < len(episodes)}
    ended = [outcomes[i] for i in sorted(present) if i in outcomes]
    manifest.update(
        complete=len(shards) == len(episodes),
        episodes=len(shards),
        examples=examples,
        dagger_steps=dagger_steps,
        label_actions=dict(sorted(actions.items())),
        calls_by_tag=dict(sorted(tags.items())),
        rollouts_succeeded=sum(bool(o.get("success")) for o in ended),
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
        f"| calls by purpose | {manifest.get('calls_by_tag')} |",
        f"| label actions (each decision's first primitive) | {manifest.get('label_actions')} |",
        f"| rollouts that succeeded (expert and DAgger answers alike) | "
        f"{manifest.get('rollouts_succeeded')} of {manifest.get('episodes')} |",
        f"| scenes | {len(manifest.get('scenes', []))} |",
        f"| format version | {manifest['format_version']} |",
        *(f"| warning | {w} |" for w in manifest.get("warnings", [])),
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
    manifest = read_json_file(path, unreadable=f"{path}: cannot read it ({{reason}})")
    version = manifest.get("format_version") if isinstance(manifest, dict) else None
    if version not in READABLE_VERSIONS:
        readable = ", ".join(map(str, READABLE_VERSIONS))
        raise PlugnavError(
            f"{out}: export format version {version!r}, this plugnav reads versions {readable}; export it again"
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


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, in hex."""
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def check_shards(out_dir: str | Path, manifest: dict[str, Any]) -> list[Path]:
    """The shards the manifest lists, each checked against the hash it had when written.

    An export written before shards were listed gets its shards as they are.

    Raises:
        PlugnavError: a listed shard is missing or altered, or a shard on disk is not listed.
    """
    out = Path(out_dir)
    on_disk = shard_paths(out)
    listed = manifest.get("shards")
    if not isinstance(listed, dict):
        counted = manifest.get("episodes")
        if isinstance(counted, int) and manifest.get("complete") and len(on_disk) != counted:
            raise PlugnavError(
                f"{out}: {len(on_disk)} shard(s) in {DATA_DIR}/, the manifest counts {counted}; a shard was removed "
                "or added: export again"
            )
        return on_disk
    missing = sorted(set(listed) - {p.name for p in on_disk})
    if missing:
        raise PlugnavError(
            f"{out}: {len(missing)} shard(s) the manifest lists are missing ({', '.join(missing[:3])}); rerun the "
            "same `plugnav data export` command to write them again"
        )
    unlisted = sorted({p.name for p in on_disk} - set(listed))
    if unlisted:
        raise PlugnavError(f"{out}: {DATA_DIR}/{unlisted[0]} is not in the manifest (not written by this export)")
    for shard in on_disk:
        if file_sha256(shard) != listed[shard.name].get("sha256"):
            raise PlugnavError(
                f"{out}: {DATA_DIR}/{shard.name} was changed or truncated after the export wrote it (its hash "
                "differs from the manifest's); delete it and rerun the same `plugnav data export` command"
            )
    return on_disk


def shard_paths(out_dir: str | Path) -> list[Path]:
    """The export's data shards, in episode order."""
    return sorted((Path(out_dir) / DATA_DIR).glob("episode-*.parquet"))


def _write_json(path: Path, document: dict[str, Any]) -> None:
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(document, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    partial.replace(path)
