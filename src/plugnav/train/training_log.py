"""``plugnav train sft``'s console output: one line per logging step and a closing summary.

transformers' own output (a tqdm bar nested with the evaluation's, raw ``{'loss': ...}`` dicts from its printer)
is replaced by :func:`progress_line` and :func:`summary_line`, written through the command's log.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any


def clock(seconds: float) -> str:
    """``H:MM:SS`` of a duration."""
    whole = max(0, round(seconds))
    return f"{whole // 3600}:{whole % 3600 // 60:02d}:{whole % 60:02d}"


def progress_line(
    step: int,
    max_steps: int,
    logs: Mapping[str, Any],
    examples_per_step: int,
    elapsed_s: float,
    steps_run: int | None = None,
) -> str | None:
    """One line for a logged step (train loss and learning rate, or the validation loss); ``None`` for others.

    ``steps_run``: steps taken in ``elapsed_s`` (fewer than ``step`` after a resume; default ``step``).
    """
    ran = step if steps_run is None else steps_run
    done = f"step {step}/{max_steps}"
    if "eval_loss" in logs:
        return f"{done}: validation loss {float(logs['eval_loss']):.4f}"
    if "loss" not in logs:
        return None
    rate = ran * examples_per_step / elapsed_s if elapsed_s > 0 else 0.0
    eta = (max_steps - step) * elapsed_s / ran if ran > 0 else 0.0
    lr = float(logs.get("learning_rate", 0.0))
    return f"{done}: loss {float(logs['loss']):.4f}, lr {lr:.2e}, {rate:.1f} examples/s, ETA {clock(eta)}"


def summary_line(history: list[Mapping[str, Any]], steps: int, examples_per_step: int, elapsed_s: float) -> str:
    """The closing line: steps, time, throughput and the last train and validation losses."""
    train = [e["loss"] for e in history if "loss" in e]
    val = [e["eval_loss"] for e in history if "eval_loss" in e]
    rate = steps * examples_per_step / elapsed_s if elapsed_s > 0 else 0.0
    losses = f"final train loss {float(train[-1]):.4f}" if train else "no train loss logged"
    if val:
        losses += f", validation loss {float(val[-1]):.4f}"
    return f"trained {steps} step(s) in {clock(elapsed_s)} ({rate:.1f} examples/s); {losses}"


def progress_callback(transformers: Any, log: Callable[[str], None], examples_per_step: int) -> Any:
    """A ``TrainerCallback`` writing :func:`progress_line` per logging step; ``.summary(state)``: the last line."""

    class ProgressLines(transformers.TrainerCallback):
        def __init__(self) -> None:
            self.started = time.monotonic()
            self.first_step = 0

        def on_train_begin(self, args: Any, state: Any, control: Any, **kwargs: Any) -> None:
            self.started = time.monotonic()
            self.first_step = state.global_step  # a resumed run counts its rate from where it resumed

        def on_log(self, args: Any, state: Any, control: Any, logs: Any = None, **kwargs: Any) -> None:
            ran = state.global_step - self.first_step
            elapsed = time.monotonic() - self.started
            line = progress_line(state.global_step, state.max_steps, logs or {}, examples_per_step, elapsed, ran)
            if line is not None:
                log(line)

        def summary(self, state: Any) -> str:
            """The closing line, after the last validation loss is in ``state.log_history``."""
            ran = state.global_step - self.first_step
            return summary_line(state.log_history, ran, examples_per_step, time.monotonic() - self.started)

    return ProgressLines()
