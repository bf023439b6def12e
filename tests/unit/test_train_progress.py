"""train sft's console lines: one per logging step, a closing summary, no raw dicts."""

from __future__ import annotations

from plugnav.train.training_log import clock, progress_line, summary_line


def test_a_logging_step_is_one_line_with_loss_lr_rate_and_eta() -> None:
    line = progress_line(5, 20, {"loss": 6.5812, "learning_rate": 0.00018, "grad_norm": 1.2}, 4, 10.0)
    assert line == "step 5/20: loss 6.5812, lr 1.80e-04, 2.0 examples/s, ETA 0:00:30"
    assert progress_line(5, 20, {"eval_loss": 6.1}, 4, 10.0) == "step 5/20: validation loss 6.1000"
    assert progress_line(5, 20, {"train_runtime": 3.0}, 4, 10.0) is None  # the trainer's own totals: not a step


def test_a_resumed_run_counts_its_rate_from_where_it_resumed() -> None:
    line = progress_line(12, 20, {"loss": 1.0, "learning_rate": 1e-4}, 2, 8.0, steps_run=4)
    assert line is not None and line.endswith("1.0 examples/s, ETA 0:00:16")


def test_the_summary_names_steps_time_rate_and_last_losses() -> None:
    history = [{"loss": 6.0, "step": 1}, {"eval_loss": 5.9}, {"loss": 5.5}, {"eval_loss": 5.4, "step": 2}]
    assert summary_line(history, 2, 4, 4.0) == (
        "trained 2 step(s) in 0:00:04 (2.0 examples/s); final train loss 5.5000, validation loss 5.4000"
    )
    assert clock(3725) == "1:02:05"
