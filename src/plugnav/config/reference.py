"""The configuration reference page, generated from the fields' metadata: ``python -m plugnav.config.reference``.

``make config-doc`` writes ``docs/configuration.md``; ``--check`` exits 1 (and says the command that fixes it)
when the page on disk differs from what the code generates.
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import sys
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from plugnav.config.keys import RENAMED, Key, config_keys
from plugnav.config.presets import PRESETS
from plugnav.config.rules import choices_of, describe_range, doc_of, range_of, table_of
from plugnav.config.sections import Config

PAGE = Path("docs/configuration.md")
FIX = "make config-doc (python -m plugnav.config.reference)"

_INTRO = """\
# Configuration

<!-- Generated from the config dataclasses by `python -m plugnav.config.reference` (`make config-doc`): edit the
fields' knob(...) in src/plugnav/config/sections.py (spec: src/plugnav/core.py), not this page. -->

Every setting is a key `section.name`. Later sources win: the defaults, then `--preset`, then `--config FILE`
(TOML or JSON with the same sections), then each `--set KEY=VALUE`, then a command's own flags:

```
plugnav eval --out runs/mine --preset paper --config my.toml --set run.max_steps=40 --set agent.history_window=3
```

```toml
[run]
max_steps = 40

[agent]
history_window = 3
```

A value is checked wherever a configuration is built (a flag, `--set`, a file, a preset or Python code), and a
bad one is a one-line error naming the key and what was expected. An unknown key lists the valid ones; a
renamed key names its new name. Ranges include both ends; *any* means every number is valid. A key that takes
a name from one of plugnav's tables also takes a `module:Class` of your own.
"""


def render_markdown(root: type = Config) -> str:
    """The reference page: an intro, the presets, one table per section (every key) and the renamed keys.

    Args:
        root: the top-level config class whose sections are documented (the real ``Config`` but in tests).
    """
    keys = config_keys(root)
    out = [_INTRO, _presets(PRESETS)]
    sections: dict[str, list[Key]] = {}
    for key in keys:
        sections.setdefault(key.section, []).append(key)
    for section, members in sections.items():
        out.append(_section(section, members))
    out.append(_renamed(RENAMED))
    return "\n".join(out)


def stale(committed: str, generated: str) -> str | None:
    """What is wrong with a committed page that differs from the generated one; ``None`` when it is current."""
    if committed == generated:
        return None
    old, new = committed.splitlines(), generated.splitlines()
    line = next((i for i, (a, b) in enumerate(zip(old, new, strict=False)) if a != b), min(len(old), len(new)))
    shown = new[line] if line < len(new) else "(end of page)"
    return f"{PAGE} is out of date at line {line + 1} (expected: {shown}); run {FIX}"


def _presets(presets: Mapping[str, Mapping[str, Any]]) -> str:
    rows = ["## Presets", "", "`--preset NAME` applies these keys before a config file and `--set`.", ""]
    rows += ["| preset | keys |", "|---|---|"]
    for name, overrides in presets.items():
        rows.append(f"| `{name}` | {', '.join(f'`{k}={_value(v)}`' for k, v in overrides.items())} |")
    return "\n".join(rows) + "\n"


def _section(section: str, members: list[Key]) -> str:
    owner = members[0].owner
    summary = (owner.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ").replace("``", "`")
    rows = [f"## `{section}`", ""]
    if summary and not summary.startswith(owner.__name__ + "("):  # dataclasses make up a signature docstring
        rows += [summary, ""]
    rows += ["| key | type | default | valid values | description |", "|---|---|---|---|---|"]
    for key in members:
        cells = [f"`{key.key}`", _type(key.hint), _default(key.field), _valid(key), _cell(doc_of(key.field))]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def _renamed(renamed: Mapping[str, str]) -> str:
    rows = ["## Renamed keys", ""]
    rows.append(
        "An old key in `--set` or a config file is an error that names the new one; the `config.json` of a run "
        "folder made before a rename is read under the new names, so such folders still resume, merge, compare "
        "and report."
    )
    rows += ["", "| old key | new key |", "|---|---|"]
    rows += [f"| `{old}` | `{new}` |" for old, new in renamed.items()]
    return "\n".join(rows) + "\n"


def _type(hint: Any) -> str:
    if typing.get_origin(hint) is Literal:
        return "str"
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return "action" if hint.__name__ == "Action" else hint.__name__.lower()
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if args:
        return _type(args[0]) + " or none"
    return getattr(hint, "__name__", str(hint))


def _default(f: dataclasses.Field[Any]) -> str:
    if f.default is not dataclasses.MISSING:
        return f"`{_value(f.default)}`"
    if f.default_factory is not dataclasses.MISSING:
        return f"`{_value(f.default_factory())}`"
    return "(required)"


def _value(value: Any) -> str:
    if isinstance(value, enum.Enum):
        value = value.value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def _valid(key: Key) -> str:
    bounds = range_of(key.field)
    if bounds is not None:
        return describe_range(*bounds)
    choices = choices_of(key.field, key.hint)
    if choices is not None:
        names = ", ".join(f"`{c}`" for c in choices)
        return f"{names} or `module:Class`" if table_of(key.field) is not None else names
    if key.hint is bool:
        return "`true`, `false`"
    return "text"


def _cell(text: str) -> str:
    # Markdown would read <name> as an HTML tag and a lone * as emphasis.
    return text.replace("|", "\\|").replace("<", "&lt;").replace("*", "\\*")


def main(argv: Sequence[str] | None = None) -> int:
    """Write the reference page (default ``docs/configuration.md``), or with ``--check`` compare it."""
    parser = argparse.ArgumentParser(prog="python -m plugnav.config.reference", description=__doc__)
    parser.add_argument("--out", type=Path, default=PAGE, help=f"the page to write (default: {PAGE})")
    parser.add_argument("--check", action="store_true", help="only compare: exit 1 when the page is out of date")
    args = parser.parse_args(argv)
    generated = render_markdown()
    if args.check:
        committed = args.out.read_text(encoding="utf-8") if args.out.exists() else ""
        problem = stale(committed, generated)
        if problem is not None:
            print(problem, file=sys.stderr)
            return 1
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(generated, encoding="utf-8")
    print(f"wrote {args.out} ({len(generated.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
