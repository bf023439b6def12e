"""The GPU check's stages, in order; each appends its numbers to one JSON as it finishes (tools/gpu_check.sh).

    python tools/gpu_check.py --out DIR [--smoke] [--export DIR]

Stages, on the 7B-shaped random model (``--smoke``: the tiny one on the CPU) and then on the ``base`` tiny
model: the seed agent's step at K = 1 and K = 8 with a forced reply length and with the reply schema, the
decode rate against the memory-bandwidth limit, a short evaluation of embedded episodes (it renders: where
rendering fails it is skipped with its reason) and 20 LoRA SFT steps. ``DIR/gpu_check.json`` holds the result,
``DIR/gpu_check.log`` the log.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from plugnav.bench import gpu as check
from plugnav.bench import machine
from plugnav.train.export import ExportSettings, export_dataset
from plugnav.train.speed import measure_sft
from plugnav.vlm import device, make_vlm
from plugnav.vlm.seven_b import SOURCE
from plugnav.vlm.tiny import SEVEN_B_SHAPE, make_tiny_checkpoint

RESULT = "gpu_check.json"
LOG = "gpu_check.log"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="the GPU check's measurements")
    parser.add_argument("--out", required=True, help="folder for gpu_check.json, the log and scratch files")
    parser.add_argument("--smoke", action="store_true", help="tiny model on the CPU, two episodes, a few steps")
    parser.add_argument("--export", default="", help="an SFT export to train on (default: export here)")
    parser.add_argument("--commit", default=os.environ.get("GPU_CHECK_COMMIT", "unknown"), help="the code's commit")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log_file = (out / LOG).open("a", encoding="utf-8")

    def say(line: str) -> None:
        stamped = f"[{time.strftime('%H:%M:%S')}] {line}"
        print(stamped, flush=True)
        log_file.write(stamped + "\n")
        log_file.flush()

    settings = check.SMOKE if args.smoke else check.FULL
    header: dict[str, Any] = {
        "commit": args.commit,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "smoke": args.smoke,
        "machine": machine(),
        "device": device.describe(),
        "settings": settings.__dict__,
        "seven_b_architecture": SOURCE,
    }
    result = check.StageLog(out / RESULT, header, say)
    start = time.perf_counter()
    bandwidth = result.stage("bandwidth", lambda: {"copy_gbs": device.copy_bandwidth_gbs()})
    gbs = bandwidth["copy_gbs"] if bandwidth else float("nan")
    export = Path(args.export) if args.export else out / "sft-export"
    main_size = "tiny" if args.smoke else SEVEN_B_SHAPE
    models = (("main", main_size), ("base", "base")) if settings.compare_base else (("main", main_size),)
    for label, size in models:
        folder = out / f"model-{size}"
        if not (folder / "config.json").is_file():
            make_tiny_checkpoint(folder, size=size, allow_cpu=args.smoke)
        _model_stages(result, label, str(folder), settings, gbs, out)
        if not (export / "plugnav_export.json").is_file():
            result.stage("export", lambda: _export(export, settings))
        result.stage(
            f"{label}_sft",
            lambda folder=folder, label=label: measure_sft(
                str(folder), export, out / f"sft-{label}", steps=settings.sft_steps, batch_size=settings.sft_batch_size
            ),
        )
        device.release_memory()
    result.note("modules_imported", check.imported_modules())
    result.note("total_seconds", round(time.perf_counter() - start, 1))
    say(f"done: {out / RESULT}")
    log_file.close()
    return 0


def _model_stages(
    result: check.StageLog, label: str, folder: str, settings: check.CheckSettings, gbs: float, out: Path
) -> None:
    """Load ``folder`` once; step latency forced and with the schema, decode rate, the evaluation."""
    config = check.paper_config(
        {
            "vlm.backend": "hf",
            "vlm.model": folder,
            "agent.max_new_tokens": settings.max_new_tokens,
            # Forced length where there is no grammar: the step budget, and the decode measurement's.
            "hf.min_new_tokens": max(settings.max_new_tokens, settings.decode_tokens),
            "run.episodes": f"embedded:val_unseen:{settings.eval_episodes}",
            "run.limit": settings.eval_episodes,
            "run.batch": settings.eval_batch,
            "run.max_steps": settings.eval_max_steps,
            "run.save_frames": "off",
            **({"hf.min_pixels": settings.pixels, "hf.max_pixels": settings.pixels} if settings.pixels else {}),
        }
    )
    holder: dict[str, Any] = {}

    def load() -> dict[str, Any]:
        device.reset_peak_memory()
        begun = time.perf_counter()
        holder["model"] = make_vlm(config)
        return {
            "load_s": time.perf_counter() - begun,
            "weight_gb": device.parameter_bytes(holder["model"]) / 1e9,
            "peak_memory_gib": device.peak_memory_gib(),
        }

    loaded = result.stage(f"{label}_load", load)
    if loaded is None:
        return
    model = holder.pop("model")
    steps = {"batch_sizes": settings.batch_sizes, "timed_steps": settings.timed_steps, "spec": config.spec}

    def with_peak(measure: Any) -> Any:
        def run() -> dict[str, Any]:
            device.reset_peak_memory()
            numbers = measure()
            return {**numbers, "peak_memory_gib": device.peak_memory_gib()}

        return run

    fixed_cfg = check.fixed_length(config.agent)
    result.stage(
        f"{label}_fixed",
        with_peak(lambda: check.measure_steps(model, agent_cfg=fixed_cfg, structured=False, **steps)),
    )
    result.stage(
        f"{label}_schema",
        with_peak(lambda: check.measure_steps(model, agent_cfg=config.agent, structured=True, **steps)),
    )
    weight_bytes = int(loaded["weight_gb"] * 1e9)
    result.stage(
        f"{label}_decode",
        with_peak(
            lambda: check.measure_decode(
                model,
                agent_cfg=fixed_cfg,
                spec=config.spec,
                weight_bytes=weight_bytes,
                bandwidth_gbs=gbs,
                tokens=settings.decode_tokens,
                repeats=settings.decode_repeats,
            )
        ),
    )
    # The evaluation decodes at its natural length: the forced minimum would make every reply the full budget.
    eval_config = replace(config, hf=replace(config.hf, min_new_tokens=0))
    result.stage(f"{label}_eval", with_peak(lambda: check.measure_eval(eval_config, out / f"eval-{label}", model)))
    # The model (8.3 B parameters on the GPU) is dropped with this frame; the caller releases the cached blocks.


def _export(export: Path, settings: check.CheckSettings) -> dict[str, Any]:
    pixels = {"hf.min_pixels": settings.pixels, "hf.max_pixels": settings.pixels} if settings.pixels else {}
    config = check.paper_config({"run.max_steps": settings.export_max_steps, **pixels})
    done = export_dataset(
        ExportSettings(episodes=f"embedded:train:{settings.export_episodes}"), config, export, log=lambda _l: None
    )
    return {"episodes": float(done.episodes), "examples": float(done.examples)}


if __name__ == "__main__":
    sys.exit(main())
