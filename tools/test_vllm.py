"""`make test-vllm`: every built-in strategy and its options through vLLM's CPU build, serving the tiny checkpoint.

One server is started with the flags `plugnav vlm serve-args` gives for the widest of the cells (so a cell
that needs more than its flags say fails here). Each cell is a lockstep (K=4) evaluation of two embedded
episodes through the OpenAI backend; it passes when no episode ends in an error and its records have the keys
of the same cell run by the transformers backend in-process. Prints one line per cell (calls, images per
call) and the total time; writes the measurements as JSON.

    python tools/test_vllm.py --vllm-python ~/.cache/plugnav/vllm-cpu/bin/python --out /tmp/test-vllm
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import urllib.request
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from plugnav.bench.serve_args import widest_serve_args
from plugnav.bench.server import free_port
from plugnav.cli import main as plugnav
from plugnav.config import build_config
from plugnav.core import ImagePart, VideoPart
from plugnav.eval.run_folder import read_records
from plugnav.vlm import openai_compat

BATCH = 4  # lockstep slots
EPISODES = 2
MAX_STEPS = 40  # a waypoints look-around takes 24 turns before its first decision
SERVER_START_S = 900.0  # vLLM CPU on two loaded cores took minutes to start


@dataclass(frozen=True)
class Cell:
    name: str
    sets: tuple[str, ...]  # --set KEY=VALUE items


CELLS = (
    Cell("seed", ("agent.strategy=seed",)),
    Cell("seed look-around, stop votes 2", ("agent.strategy=seed", "agent.look_around=start", "agent.stop_votes=2")),
    Cell("waypoints", ("agent.strategy=waypoints",)),
    Cell("waypoints panorama 12", ("agent.strategy=waypoints", "spec.panorama_views=12", "agent.look_around_views=12")),
    Cell(
        "waypoints plain frame, stop votes 2, no look-around",
        ("agent.strategy=waypoints", "waypoints.plain_frame=true", "agent.stop_votes=2", "agent.look_around=never"),
    ),
    Cell("graph", ("agent.strategy=graph",)),
    Cell("graph, stop votes 2, no picture", ("agent.strategy=graph", "agent.stop_votes=2", "graph.picture=false")),
)


def _overrides(cell: Cell) -> dict[str, str]:
    return dict(item.split("=", 1) for item in cell.sets)


def _eval(cell: Cell, out: Path, backend: list[str]) -> int:
    args = [
        "eval", "--episodes", f"embedded:val_unseen:{EPISODES}", "--agent", "vlm", *backend,
        "--batch", str(BATCH), "--max-steps", str(MAX_STEPS), "--save-frames", "off", "--out", str(out),
        "--set", "run.max_consecutive_errors=0",
    ]  # fmt: skip
    for item in cell.sets:
        args += ["--set", item]
    return plugnav(args)


def _key_paths(value: Any, prefix: str = "") -> set[str]:
    """Every key path of a JSON value (list items merged): the record's shape, whatever the values."""
    if isinstance(value, dict):
        paths = set()
        for key, item in value.items():
            paths.add(f"{prefix}.{key}")
            paths |= _key_paths(item, f"{prefix}.{key}")
        return paths
    if isinstance(value, list):
        return set().union(*(_key_paths(item, prefix + "[]") for item in value)) if value else set()
    return set()


def _record_keys(folder: Path) -> set[str]:
    lines = (folder / "episodes.jsonl").read_text(encoding="utf-8").splitlines()
    keys = set().union(*(_key_paths(json.loads(line)) for line in lines))
    # A strategy's extras hold what was chosen (a vetoed stop, a plan's remaining moves), so their keys follow the
    # replies, not the backend: the shape compared is every key outside a decision's extras.
    return {k for k in keys if ".extras." not in k}


def _wait_for(url: str, process: subprocess.Popen, log: Path) -> float:
    start = time.monotonic()
    while time.monotonic() - start < SERVER_START_S:
        if process.poll() is not None:
            sys.exit(f"vLLM exited with {process.returncode} before it served; see {log}")
        try:
            with urllib.request.urlopen(f"{url}/models", timeout=5) as reply:
                if reply.status == 200:
                    return time.monotonic() - start
        except OSError:
            pass
        time.sleep(2.0)
    process.terminate()
    sys.exit(f"vLLM did not serve within {SERVER_START_S:.0f} s; see {log}")


def run(vllm_python: str, out: Path, checkpoint: Path | None) -> int:
    started = time.monotonic()
    out.mkdir(parents=True, exist_ok=True)
    if checkpoint is None:
        checkpoint = out / "tiny"
        if not (checkpoint / "config.json").is_file():
            plugnav(["vlm", "make-tiny", "--out", str(checkpoint)])
    configs = [build_config(overrides=_overrides(cell)) for cell in CELLS]
    flags = widest_serve_args(configs)  # not capped at the tiny checkpoint's 4096 positions: see vllm_cpu.sh
    port = free_port()
    url = f"http://127.0.0.1:{port}/v1"
    log = out / "vllm.log"
    env = {**os.environ, "VLLM_TARGET_DEVICE": "cpu", "HF_HUB_OFFLINE": "1", "VLLM_ALLOW_LONG_MAX_MODEL_LEN": "1"}
    env.setdefault("VLLM_CPU_KVCACHE_SPACE", "2")
    command = [
        vllm_python, "-m", "vllm.entrypoints.openai.api_server", "--model", str(checkpoint),
        "--host", "127.0.0.1", "--port", str(port), "--dtype", "float32", "--enforce-eager", *flags.args,
    ]  # fmt: skip
    print("plugnav: vllm serve flags:", flags.command_line(), flush=True)
    with log.open("w") as sink:
        server = subprocess.Popen(command, stdout=sink, stderr=subprocess.STDOUT, env=env)
    results: list[dict[str, Any]] = []
    failed = 0
    try:
        start_s = _wait_for(url, server, log)
        print(f"plugnav: vLLM serving after {start_s:.0f} s", flush=True)
        for index, cell in enumerate(CELLS):
            images: list[int] = []
            videos: list[int] = []
            results.append(_run_cell(index, cell, out, url, checkpoint, images, videos))
            failed += not results[-1]["passed"]
    finally:
        server.terminate()
        try:
            server.wait(timeout=60)
        except subprocess.TimeoutExpired:
            server.kill()
    total = time.monotonic() - started
    summary = {"seconds": round(total, 1), "server_start_s": round(start_s, 1), "flags": flags.args, "cells": results}
    (out / "test-vllm.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(f"plugnav: test-vllm {'passed' if not failed else f'FAILED ({failed} cell(s))'} in {total:.0f} s")
    return 1 if failed else 0


def _run_cell(
    index: int, cell: Cell, out: Path, url: str, checkpoint: Path, images: list[int], videos: list[int]
) -> dict[str, Any]:
    counted = _count_frames(images, videos)
    folder = out / f"cell-{index}"
    reference = out / f"cell-{index}-hf"
    for path in (folder, reference):
        subprocess.run(["rm", "-rf", str(path)], check=True)
    t0 = time.monotonic()
    try:
        code = _eval(cell, folder, ["--vlm", "openai", "--base-url", url, "--model", str(checkpoint),
                                    "--set", "openai.structured_output_style=vllm"])  # fmt: skip
    finally:
        counted()
    seconds = time.monotonic() - t0
    records = read_records(folder) if (folder / "episodes.jsonl").exists() else []
    errors = [r.error for r in records if r.error]
    _eval(cell, reference, ["--vlm", "hf", "--model", str(checkpoint)])
    missing = sorted(_record_keys(reference) ^ _record_keys(folder)) if records else ["no records"]
    tags = Counter(call.tag for r in records for decision in r.decisions for call in decision.calls)
    passed = code in (0, 1) and not errors and len(records) == EPISODES and not missing
    line = (
        f"{'ok  ' if passed else 'FAIL'} {cell.name}: {len(images)} calls ({dict(tags)}), images per call "
        f"{min(images, default=0)}-{max(images, default=0)}, {len(records)} episodes, {len(errors)} errors, "
        f"{seconds:.0f} s"
    )
    print(line + (f"; shape differs from transformers: {missing[:5]}" if missing else ""), flush=True)
    if errors:
        print(f"     first error: {errors[0]}", flush=True)
    return {
        "cell": cell.name,
        "sets": list(cell.sets),
        "passed": passed,
        "exit_code": code,
        "calls": len(images),
        "calls_by_tag": dict(tags),
        "images_per_call": dict(sorted(Counter(images).items())),
        "videos_per_call": dict(sorted(Counter(videos).items())),
        "episodes": len(records),
        "errors": errors,
        "seconds": round(seconds, 1),
        "shape_differences": missing,
    }


def _count_frames(images: list[int], videos: list[int]):
    """Count the image and video parts of every conversation the OpenAI backend sends; returns the undo."""
    original = openai_compat.OpenAIVisionLanguageModel.generate

    def generate(self, batch: Sequence, settings):  # type: ignore[no-untyped-def]
        for conversation in batch:
            parts = [part for message in conversation for part in message.content]
            images.append(sum(isinstance(part, ImagePart) for part in parts))
            videos.append(sum(isinstance(part, VideoPart) for part in parts))
        return original(self, batch, settings)

    openai_compat.OpenAIVisionLanguageModel.generate = generate  # type: ignore[method-assign]

    def undo() -> None:
        openai_compat.OpenAIVisionLanguageModel.generate = original  # type: ignore[method-assign]

    return undo


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vllm-python", required=True, help="the python of vLLM's CPU build (vllm_cpu.sh setup)")
    parser.add_argument("--out", required=True, type=Path, help="work folder (runs, server log, test-vllm.json)")
    parser.add_argument("--checkpoint", type=Path, default=None, help="a tiny checkpoint (default: made in --out)")
    args = parser.parse_args()
    sys.exit(run(args.vllm_python, args.out, args.checkpoint))
