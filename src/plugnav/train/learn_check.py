"""What a learned navigator did, next to the runs it is compared with: paired tests and behaviour per run.

``python -m plugnav.train.learn_check TRAINED RUN...`` prints two Markdown tables from run folders: for each
other run, the paired sign test on per-episode final distance to the goal (the runs must share episodes) and
McNemar's exact test on success; and for every run, its action shares, collisions, stops and stop timing.
"""

from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from plugnav.eval.run_folder import read_records
from plugnav.scoring.records import EpisodeRecord, compute_metrics


@dataclass(frozen=True)
class Paired:
    """How run A compares with run B on the episodes both ran."""

    episodes: int
    closer: int  # episodes where A ended closer to the goal than B
    farther: int  # ... farther
    sign_p: float  # two-sided exact sign test on closer vs farther (ties dropped)
    only_a: int  # episodes A succeeded in and B did not
    only_b: int
    mcnemar_p: float  # two-sided exact McNemar test on the discordant successes


def binomial_two_sided(k: int, n: int) -> float:
    """Two-sided exact p-value of ``k`` successes in ``n`` fair coin flips (``scipy.stats.binomtest``; 1.0 at n = 0)."""
    if n == 0:
        return 1.0
    from scipy.stats import binomtest

    return float(binomtest(k, n, 0.5).pvalue)


def paired(a: Sequence[EpisodeRecord], b: Sequence[EpisodeRecord]) -> Paired:
    """Compare two runs episode by episode (matched by episode id)."""
    by_id = {r.episode_id: compute_metrics(r) for r in b}
    pairs = [(compute_metrics(r), by_id[r.episode_id]) for r in a if r.episode_id in by_id]
    closer = sum(x["distance_to_goal"] < y["distance_to_goal"] for x, y in pairs)
    farther = sum(x["distance_to_goal"] > y["distance_to_goal"] for x, y in pairs)
    only_a = sum(x["success"] > 0 and not y["success"] > 0 for x, y in pairs)
    only_b = sum(y["success"] > 0 and not x["success"] > 0 for x, y in pairs)
    return Paired(
        len(pairs),
        closer,
        farther,
        binomial_two_sided(closer, closer + farther),
        only_a,
        only_b,
        binomial_two_sided(only_a, only_a + only_b),
    )


def behaviour_row(name: str, records: Sequence[EpisodeRecord]) -> str:
    """One Markdown row: action shares, collisions per forward step, episodes ended by stop, mean stop step."""
    decisions = [d for r in records for d in r.decisions]
    actions = Counter(d.action for d in decisions)
    total = max(1, len(decisions))
    forward = actions.get("move_forward", 0)
    collisions = sum(d.collided for d in decisions)
    stops = [r.steps for r in records if r.stop_called]
    share = " / ".join(
        f"{100 * actions.get(a, 0) / total:.0f}" for a in ("move_forward", "turn_left", "turn_right", "stop")
    )
    stop_step = f"{sum(stops) / len(stops):.1f}" if stops else "–"
    return (
        f"| {name} | {len(decisions)} | {share} | {100 * collisions / max(1, forward):.0f} | "
        f"{len(stops)}/{len(records)} | {stop_step} |"
    )


def report(trained: str | Path, others: Sequence[str | Path]) -> str:
    """Both tables for ``trained`` against ``others``."""
    mine = read_records(trained)
    lines = [
        f"Paired against `{Path(trained).name}` (sign test on final distance; McNemar on success):",
        "",
        "| run | episodes | trained closer | trained farther | sign p | success only trained | only other | "
        "McNemar p |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for other in others:
        p = paired(mine, read_records(other))
        lines.append(
            f"| {Path(other).name} | {p.episodes} | {p.closer} | {p.farther} | {p.sign_p:.3f} | {p.only_a} | "
            f"{p.only_b} | {p.mcnemar_p:.3f} |"
        )
    lines += [
        "",
        "| run | steps | forward / left / right / stop (%) | collisions per forward step (%) | ended by stop | "
        "mean stop step |",
        "|---|---|---|---|---|---|",
    ]
    lines += [behaviour_row(Path(run).name, read_records(run)) for run in (trained, *others)]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 2:
        print("usage: python -m plugnav.train.learn_check TRAINED_RUN OTHER_RUN...", file=sys.stderr)
        return 2
    print(report(args[0], args[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
