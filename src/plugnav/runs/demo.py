"""``plugnav demo`` (``make demo``): Duan and Tang's protocol offline, three agents, tables and reports.

It runs the first 20 episodes of ``embedded:val_unseen`` with 50 steps (``--preset paper``) for the
zero-movement baseline, the oracle (an upper bound that checks the simulator and the metrics) and
the VLM agent on a tiny, randomly initialised Qwen2.5-VL checkpoint (a pipeline check: it has no
skill). The demo lives here, not in ``eval``, because it writes reports, and ``report`` sits above
``eval`` in the import layers.
"""

from __future__ import annotations

import time
from pathlib import Path

from plugnav.config import apply_overrides, build_config
from plugnav.eval.evaluation import evaluate
from plugnav.report.html import write_report
from plugnav.report.table import compare

DEMO_EPISODES = "embedded:val_unseen"
TINY_DIR = "tiny-qwen"  # under the demo folder; built once
# The untrained model decodes greedily, so its replies follow from its random weights: with seeds 0 and 1 the
# first reply is `stop` in every episode, which would check one step per episode. With seed 2 the replies vary
# with the prompt (mostly `move_forward`, now and then `stop`): episodes run to their stop or the step limit.
TINY_SEED = 2
TINY_LABEL = "untrained tiny Qwen2.5-VL: pipeline check"
DEMO_BATCH = 4  # the tiny VLM's episodes go in lockstep batches of 4 (greedy: the same records as one at a time)
# (run folder, agent kind, label); the VLM runs first: importing transformers (and with it triton's LLVM) after
# Mesa's llvmpipe is loaded by a simulator crashes the process, the other order is fine.
DEMO_RUNS: tuple[tuple[str, str, str], ...] = (
    ("vlm", "vlm", TINY_LABEL),
    ("zero", "zero", "zero movement"),
    ("oracle", "oracle", "oracle (shortest path; upper bound)"),
)
TABLE_ORDER = ("zero", "oracle", "vlm")  # the comparison table: baselines first
# The untrained model's replies are noise that always runs to the token cap, and its reflections fill the
# history in the prompt; shorter caps halve its step time (measured: ~1.1 s -> ~0.5 s per batch of 4) and keep
# `make demo` well under 10 minutes on 2 cores. The protocol (episodes, steps, camera) is the paper's; a real
# model runs with the defaults (128 new tokens, 300-character reflections).
TINY_OVERRIDES = {"agent.max_new_tokens": 64, "agent.reflection_max_chars": 120, "run.batch": DEMO_BATCH}


def run_demo(out_dir: str | Path, *, progress: bool | None = None) -> str:
    """Run the demo into ``out_dir`` (resuming what is there) and return the text to print.

    Returns:
        The Markdown comparison table (with the published rows), the report paths and the wall time.
    """
    from plugnav.vlm.tiny import make_tiny_checkpoint

    out = Path(out_dir)
    started = time.perf_counter()
    tiny = out / TINY_DIR
    if not (tiny / "config.json").exists():
        make_tiny_checkpoint(tiny, seed=TINY_SEED)
    base = build_config(
        preset="paper",
        overrides={"run.episodes": DEMO_EPISODES, "vlm.backend": "hf", "vlm.model": str(tiny)},
    )
    lines = []
    for name, kind, label in DEMO_RUNS:
        run_dir = out / name
        cfg = apply_overrides(base, {"agent.kind": kind, **(TINY_OVERRIDES if kind == "vlm" else {})})
        evaluate(cfg, run_dir, command=["plugnav", "demo", "--out", str(out)], progress=progress, label=label)
        lines.append(f"- {label}: {write_report(run_dir)}")
    table = compare([out / name for name in TABLE_ORDER], published=True)
    elapsed = time.perf_counter() - started
    return "\n\n".join([table, "Reports:\n" + "\n".join(lines), f"demo wall time: {elapsed:.0f} s"])
