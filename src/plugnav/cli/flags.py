"""The one table of flags that set configuration keys, and the number types every flag uses.

``eval``, ``sweep`` and ``data export`` take their key flags from :data:`KEY_FLAGS`: the key a flag sets, its
choices (a lazy table or the field's ``Literal`` type), its range and its default in ``--help`` all come from the
configuration and the tables, so nothing here repeats them.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from plugnav.errors import PlugnavError
from plugnav.tables import Entry, describe, is_target, names

MAX_EPISODES = 1_000_000  # --count, --limit: more than any split (R2R train has 10,819), so a typo stays small
MAX_MAP_PX = 8192  # scenes show --size: pixels of the longer side (a map of 100000 px took 24 GB)
MAX_FRAME_PX = 4096  # scenes view --width/--height
# train sft: a typo stays small; the rank is bounded again by the model's width, the batch by free memory
MAX_LORA_RANK = 65536
MAX_BATCH = 4096
MAX_STEPS = 10_000_000
MAX_EPOCHS = 10_000.0


@dataclass(frozen=True)
class KeyFlag:
    """A flag that sets one configuration key."""

    flag: str  # "--max-steps"
    key: str  # "run.max_steps"
    help: str  # what it does; choices, range and default are appended from the tables and the config
    swept: bool = False  # in `sweep`, comma-separated values make one more grid axis
    switch: bool = False  # a switch: given sets the key to true
    high: float | None = None  # a tighter upper bound for the flag than the key's own
    metavar: str | None = None


KEY_FLAGS: tuple[KeyFlag, ...] = (
    KeyFlag("--episodes", "run.episodes", "an R2R-CE or RxR-CE episode file, or embedded:SPLIT[:COUNT]"),
    KeyFlag("--sim", "sim.backend", "simulator backend"),
    KeyFlag("--agent", "agent.kind", "who acts", swept=True),
    KeyFlag("--strategy", "agent.strategy", "how --agent vlm decides", swept=True),
    KeyFlag("--vlm", "vlm.backend", "VLM backend"),
    KeyFlag("--model", "vlm.model", "hub id, local folder or the server's model name", swept=True),
    KeyFlag("--base-url", "openai.base_url", "OpenAI-compatible endpoint(s), comma-separated"),
    KeyFlag("--limit", "run.limit", "evaluate the first N episodes; 0 = all", high=MAX_EPISODES),
    KeyFlag("--max-steps", "run.max_steps", "step limit per episode", swept=True),
    KeyFlag("--batch", "run.batch", "K episodes in lockstep, one batched model call"),
    KeyFlag("--save-frames", "run.save_frames", "JPEG per step; auto = up to 200 episodes"),
    KeyFlag("--video", "run.video", "MP4 per episode; auto = up to 20 episodes"),
    KeyFlag("--language", "run.language", "RxR-CE: only instructions in this language", swept=True),
    KeyFlag("--shard", "run.shard", "run only shard I of N (contiguous blocks); join with `merge`", metavar="I/N"),
    KeyFlag("--executor", "run.executor", "where episodes run"),
    KeyFlag("--ray-address", "ray.address", "Ray: auto = the `ray start` cluster, or HOST:PORT"),
    KeyFlag("--retry-errors", "run.retry_errors", "run again the episodes that ended in an error", switch=True),
    KeyFlag(
        "--episode-ids",
        "run.episode_ids",
        "run only these episodes; run them again if the folder holds them",
        metavar="ID,ID,...",
    ),
    KeyFlag("--allow-off-map", "run.allow_off_map", "run episodes whose start or goal is off the floor", switch=True),
)

COMMAND_KEY_FLAGS: Mapping[str, tuple[str, ...]] = {
    "eval": tuple(f.flag for f in KEY_FLAGS),
    "sweep": (
        "--episodes",
        "--sim",
        "--agent",
        "--strategy",
        "--vlm",
        "--model",
        "--base-url",
        "--limit",
        "--max-steps",
        "--batch",
        "--save-frames",
        "--video",
        "--language",
        "--executor",
        "--ray-address",
    ),
    "data export": ("--strategy", "--sim", "--vlm", "--max-steps"),
}
"""Which key flags each command takes (its other flags are its own)."""

_BY_FLAG = {f.flag: f for f in KEY_FLAGS}


def command_group(sub: argparse._SubParsersAction, name: str, help: str) -> argparse._SubParsersAction:
    """A command with subcommands (``plugnav NAME SUBCOMMAND``): where its subcommands are added."""
    group = sub.add_parser(name, help=help)
    return group.add_subparsers(title=f"{name} commands", metavar="COMMAND")


def add_key_flags(parser: argparse.ArgumentParser, command: str) -> None:
    """Add ``command``'s key flags, each typed, bounded and described from its key."""
    for name in COMMAND_KEY_FLAGS[command]:
        flag = _BY_FLAG[name]
        dest = _dest(flag)
        if flag.switch:
            parser.add_argument(flag.flag, dest=dest, action="store_true", default=None, help=flag.help)
            continue
        swept = command == "sweep" and flag.swept
        choices = None if swept else key_choices(flag)
        kind = _number_kind(flag.key)
        parser.add_argument(
            flag.flag,
            dest=dest,
            metavar=flag.metavar,
            choices=choices,
            type=key_range(flag.key, kind=kind, high=flag.high) if kind is not None and not swept else None,
            help=_help(flag, choices, swept),
        )


def key_overrides(args: argparse.Namespace, command: str) -> dict[str, Any]:
    """The keys ``command``'s key flags set (flags not given are left out)."""
    out: dict[str, Any] = {}
    for name in COMMAND_KEY_FLAGS[command]:
        flag = _BY_FLAG[name]
        value = getattr(args, _dest(flag))
        if value is not None:
            out[flag.key] = value
    return out


def swept_flags(command: str = "sweep") -> tuple[KeyFlag, ...]:
    """The key flags whose comma-separated values make a grid axis."""
    return tuple(_BY_FLAG[name] for name in COMMAND_KEY_FLAGS[command] if _BY_FLAG[name].swept)


def add_ablation(parser: argparse.ArgumentParser, *, swept: bool = False) -> None:
    """``--ablate PART=MODE``: what the model is shown instead of the real views or instruction (keys ``ablate.*``)."""
    vision, language = ("|".join(key_choices(KeyFlag("--ablate", f"ablate.{part}", "")) or ()) for part in PARTS)
    grid = "; comma-separated modes are one more grid axis (vision=none,shuffle)" if swept else ""
    parser.add_argument(
        "--ablate",
        action="append",
        default=[],
        metavar="PART=MODE",
        help=f"show the model ablated input: vision={vision}, language={language} (repeatable; default: none){grid}",
    )


PARTS = ("vision", "language")  # what --ablate takes away


def add_config_sources(parser: argparse.ArgumentParser, *, presets: bool = True) -> None:
    """``--preset``, ``--config`` and ``--set``: where a command's configuration comes from, lowest first."""
    from plugnav.config import PRESET_NAMES

    if presets:
        parser.add_argument("--preset", choices=PRESET_NAMES, help="a protocol preset (default: none)")
    parser.add_argument("--config", dest="config_file", help="a TOML or JSON file of config sections (default: none)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="any config key, repeatable")


class TableChoices(tuple):
    """A lazy table's names as argparse choices, which also take a ``package.module:Class`` of one's own."""

    def __contains__(self, value: object) -> bool:
        return super().__contains__(value) or (isinstance(value, str) and is_target(value))


def key_choices(flag: KeyFlag) -> tuple[str, ...] | None:
    """The flag's choices: the names of the key's lazy table (or a ``module:Class``), or its ``Literal`` values;
    ``None``: any value."""
    table = _table(flag.key)
    if table is not None:
        return TableChoices(names(table))
    hint = _hint(flag.key)
    return tuple(map(str, typing.get_args(hint))) if typing.get_origin(hint) is Literal else None


def key_default(key: str) -> Any:
    """The default of a dotted configuration key."""
    section, name = key.split(".", 1)
    return getattr(getattr(_defaults(), section), name)


def bounded(low: float | None, high: float | None, *, kind: type = int) -> Callable[[str], Any]:
    """An argparse type: a number of ``kind`` within ``[low, high]`` (``None``: unbounded); argparse names the flag."""

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            expected = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expected {expected}; got {text!r}") from None
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number; got {text!r}")
        from plugnav.config import range_missed

        missed = range_missed(value, low, high)
        if missed is not None:
            raise argparse.ArgumentTypeError(f"must be {missed}; got {text}")
        return value

    parse.__name__ = kind.__name__  # argparse's messages name the type
    return parse


def key_range(key: str, *, kind: type = int, high: float | None = None) -> Callable[[str], Any]:
    """The argparse type of a flag that sets config ``key``: the key's own range, capped at ``high``."""
    low, key_high = key_bounds(key)
    if high is not None:
        key_high = high if key_high is None else min(high, key_high)
    return bounded(low, key_high, kind=kind)


def key_bounds(key: str) -> tuple[float | None, float | None]:
    from plugnav.config import key_bounds as bounds

    return bounds(key)


def _table(key: str) -> Mapping[str, Entry] | None:
    from plugnav.config import CHOICES

    return CHOICES.get(key)


def refuse_ignored_flags(cfg: Any, model_flags: dict[str, str | None]) -> None:
    """Flags that the configured run would not use are errors, not silently dropped settings."""
    given = [flag for flag, value in model_flags.items() if value is not None]
    if given and cfg.agent.kind != "vlm":
        raise PlugnavError(f"{', '.join(given)}: only used with --agent vlm; this run's agent is {cfg.agent.kind}")
    if model_flags.get("--base-url") is not None and cfg.vlm.backend != "openai":
        raise PlugnavError(f"--base-url: only used with --vlm openai; this run's backend is {cfg.vlm.backend}")


def _dest(flag: KeyFlag) -> str:
    return flag.flag.removeprefix("--").replace("-", "_")


def _help(flag: KeyFlag, choices: Sequence[str] | None, swept: bool) -> str:
    text = flag.help
    table = _table(flag.key)
    if table is not None:
        text += f": {', '.join(names(table)) if swept else describe(table)}; or a package.module:Class of your own"
    low, high = key_bounds(flag.key) if _number_kind(flag.key) is not None else (None, None)
    if flag.high is not None:
        high = flag.high if high is None else min(high, flag.high)
    if low is not None or high is not None:
        from plugnav.config import range_missed

        text += f"; {_range_text(low, high, range_missed)}"
    if swept:
        text += "; comma-separated values are swept"
    default = key_default(flag.key)
    shown = default if default != "" else "none"
    return f"{text} (default: {shown})".replace("%", "%%")


def _range_text(low: float | None, high: float | None, range_missed: Callable[..., str | None]) -> str:
    probe = (low - 1) if low is not None else (high + 1)  # type: ignore[operator]
    return str(range_missed(probe, low, high))


def _number_kind(key: str) -> type | None:
    hint = _hint(key)
    if hint is bool:
        return None
    return hint if hint in (int, float) else None


@functools.cache
def _hint(key: str) -> Any:
    section, name = key.split(".", 1)
    cls = type(getattr(_defaults(), section))
    fields = {f.name for f in dataclasses.fields(cls)}
    if name not in fields:
        raise KeyError(key)
    return typing.get_type_hints(cls)[name]


@functools.cache
def _defaults() -> Any:
    from plugnav.config import Config

    return Config()
