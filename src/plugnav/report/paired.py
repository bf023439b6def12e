"""Paired comparison of two runs: per metric, the difference over shared episodes with a 95% interval (BCa
bootstrap, exact where the sample does not vary), McNemar's exact test on success, and for a run's ablated twin
the reliance on what the ablation took away.

Episodes are paired by ``episode_id``; when the two runs hold different episode sets only the shared ones are
compared, and the text says so.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from plugnav.config import flatten
from plugnav.errors import PlugnavError
from plugnav.eval.run_folder import EXECUTION_KEYS, read_config_document, read_records
from plugnav.report.stats import McNemar, PairedDifference, mcnemar_exact, paired_bootstrap
from plugnav.scoring.records import EpisodeRecord

METRIC_HEADERS: dict[str, tuple[str, float]] = {
    "success": ("SR (%)", 100.0),
    "spl": ("SPL (%)", 100.0),
    "oracle_success": ("OS (%)", 100.0),
    "ndtw": ("nDTW (%)", 100.0),
    "sdtw": ("sDTW (%)", 100.0),
    "distance_to_goal": ("NE (m)", 1.0),
    "path_length": ("TL (m)", 1.0),
}
"""Each per-episode metric a table shows: its header with the unit and its display scale."""


def metric_columns(*metrics: str) -> tuple[tuple[str, str, float], ...]:
    """``(metric, header, scale)`` of ``metrics``, in that order."""
    return tuple((m, *METRIC_HEADERS[m]) for m in metrics)


PAIRED_METRICS = metric_columns("success", "spl", "oracle_success", "ndtw", "sdtw", "distance_to_goal", "path_length")
"""(record metric, table header, scale for printing): the metrics a paired comparison reports."""


@dataclass(frozen=True)
class PairedComparison:
    name_a: str
    name_b: str
    shared: int  # episodes in both runs (the pairs)
    only_a: int  # episodes only run A holds
    only_b: int
    differences: Mapping[str, PairedDifference]  # metric -> mean(B - A) with its interval
    mcnemar: McNemar | None  # on success; None when there are no pairs


def _name(run_dir: Path) -> str:
    try:
        return str(read_config_document(run_dir).get("label") or run_dir.name)
    except PlugnavError:
        return run_dir.name


def _scored(run_dir: Path) -> dict[str, EpisodeRecord]:
    return {r.episode_id: r for r in read_records(run_dir) if r.metrics}


def paired_comparison(run_a: str | Path, run_b: str | Path) -> PairedComparison:
    """Compare run B against run A over the episodes both hold (records without metrics are left out)."""
    a_dir, b_dir = Path(run_a), Path(run_b)
    a, b = _scored(a_dir), _scored(b_dir)
    shared = [episode_id for episode_id in a if episode_id in b]
    differences: dict[str, PairedDifference] = {}
    mcnemar = None
    if shared:
        for key, _, _ in PAIRED_METRICS:
            if all(key in a[i].metrics and key in b[i].metrics for i in shared):
                values_a = [float(a[i].metrics[key]) for i in shared]
                values_b = [float(b[i].metrics[key]) for i in shared]
                differences[key] = paired_bootstrap(values_a, values_b)
        mcnemar = mcnemar_exact(
            [a[i].metrics.get("success", 0.0) > 0 for i in shared],
            [b[i].metrics.get("success", 0.0) > 0 for i in shared],
        )
    return PairedComparison(
        name_a=_name(a_dir),
        name_b=_name(b_dir),
        shared=len(shared),
        only_a=len(set(a) - set(b)),
        only_b=len(set(b) - set(a)),
        differences=differences,
        mcnemar=mcnemar,
    )


def format_paired(comparison: PairedComparison) -> str:
    """Markdown: the pairing, a row per metric (difference B - A, its 95% interval), McNemar's p on SR."""
    c = comparison
    lines = [f"Paired: {c.name_b} - {c.name_a} over {c.shared} shared episode(s)."]
    if c.only_a or c.only_b:
        lines.append(
            f"The episode sets differ: {c.only_a} only in {c.name_a}, {c.only_b} only in {c.name_b}; "
            "only the shared episodes are paired."
        )
    if not c.shared:
        lines.append("No episode is in both runs: nothing to pair.")
        return "\n".join(lines)
    lines += ["", "| metric | difference | 95% CI | CI method | CI excludes 0 |", "|---|---|---|---|---|"]
    for key, header, scale in PAIRED_METRICS:
        d = c.differences.get(key)
        if d is None:
            continue
        mark = "yes" if d.excludes_zero else "no"
        interval = f"[{scale * d.low:+.2f}, {scale * d.high:+.2f}]"
        lines.append(f"| {header} | {scale * d.mean:+.2f} | {interval} | {d.method} | {mark} |")
    if c.mcnemar is not None:
        m = c.mcnemar
        lines.append("")
        lines.append(
            f"McNemar exact test on SR: {m.only_a} episode(s) only {c.name_a} solved, {m.only_b} only {c.name_b} "
            f"solved; p = {m.p_value:.4g}."
        )
    return "\n".join(lines)


def compare_pairs(run_dirs: Sequence[str | Path]) -> str:
    """Every run after the first compared, paired, against the first (``plugnav compare A B ...``).

    A run that is the first's ablated twin (the same configuration but for ``ablate.*``) also gets the reliance
    line: how much SR the ablation cost, with its interval and McNemar's p.
    """
    base = run_dirs[0]
    parts = []
    for other in run_dirs[1:]:
        comparison = paired_comparison(base, other)
        text = format_paired(comparison)
        ablated = ablated_twin(base, other)
        if ablated is not None:
            text += "\n\n" + format_reliance(comparison, ablated)
        parts.append(text)
    return "\n\n".join(parts)


def _config(run_dir: str | Path) -> dict[str, object]:
    try:
        return flatten(read_config_document(Path(run_dir))["config"])
    except (PlugnavError, KeyError):
        return {}


def ablated_twin(run_a: str | Path, run_b: str | Path) -> str | None:
    """``"vision=shuffle"`` when run B is run A with only ``ablate.*`` changed (A ablating nothing), else ``None``.

    How the episodes were executed (:data:`~plugnav.eval.run_folder.EXECUTION_KEYS`: a batch, workers, Ray,
    drawing) may differ between the two.

    Runs whose ablation did not apply (an agent that calls no model) are no twins: nothing was taken away.
    """
    a, b = _config(run_a), _config(run_b)
    if not a or not b or a.get("agent.kind", "vlm") != "vlm":
        return None
    differing = {k for k in set(a) | set(b) if a.get(k) != b.get(k) and k not in EXECUTION_KEYS}
    ablation = ("ablate.vision", "ablate.language")
    if not differing or any(not k.startswith("ablate.") for k in differing):
        return None
    if any(a.get(k, "none") != "none" for k in ablation):
        return None
    parts = [f"{k.split('.')[1]}={b.get(k)}" for k in ablation if b.get(k, "none") != "none"]
    return ", ".join(parts) or None


def format_reliance(comparison: PairedComparison, ablation: str) -> str:
    """The reliance line: SR of A minus SR of its ablated twin B, with the interval and McNemar's p."""
    c = comparison
    part = (
        "vision"
        if ablation.startswith("vision") and "language" not in ablation
        else ("language" if ablation.startswith("language") else "vision and language")
    )
    d = c.differences.get("success")
    if d is None or c.mcnemar is None:
        return f"{part.capitalize()} reliance ({ablation}): no shared scored episode."
    return (
        f"{part.capitalize()} reliance ({c.name_a} minus its {ablation} twin {c.name_b}): SR "
        f"{0.0 - 100 * d.mean:+.1f} points, 95% CI [{0.0 - 100 * d.high:+.1f}, {0.0 - 100 * d.low:+.1f}] "
        f"({d.method}), "
        f"McNemar p = {c.mcnemar.p_value:.4g} over {c.shared} episode(s)."
    )
