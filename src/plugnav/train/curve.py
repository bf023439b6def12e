"""The training curve: train and validation loss per optimizer step, as a PNG (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from plugnav._optional import require


def loss_series(history: Sequence[Mapping[str, Any]]) -> tuple[list[tuple[int, float]], list[tuple[int, float]]]:
    """``(step, loss)`` of the train and of the validation entries of a transformers ``log_history``."""
    train = [(int(e["step"]), float(e["loss"])) for e in history if "loss" in e and "step" in e]
    val = [(int(e["step"]), float(e["eval_loss"])) for e in history if "eval_loss" in e and "step" in e]
    return train, val


def plot_losses(history: Sequence[Mapping[str, Any]], path: str | Path, *, title: str = "") -> Path:
    """Draw both series into ``path``."""
    matplotlib = require("matplotlib", feature="the training curve", hint="pip install matplotlib")
    matplotlib.use("Agg")
    pyplot = require("matplotlib.pyplot", feature="the training curve", hint="pip install matplotlib")
    train, val = loss_series(history)
    figure, axis = pyplot.subplots(figsize=(6.4, 3.6), dpi=110)
    if train:
        axis.plot(*zip(*train, strict=True), label="train loss", color="tab:blue")
    if val:
        axis.plot(*zip(*val, strict=True), "o-", label="validation loss", color="tab:orange")
    axis.set_xlabel("optimizer step")
    axis.set_ylabel("cross-entropy on the reply tokens")
    axis.set_title(title or "plugnav train sft")
    axis.grid(alpha=0.3)
    axis.legend()
    figure.tight_layout()
    figure.savefig(path)
    pyplot.close(figure)
    return Path(path)
