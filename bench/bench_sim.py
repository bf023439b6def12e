"""Benchmark of the embedded house simulator: ``python bench/bench_sim.py [--steps N]``.

Prints steps/s at 256x256 (render + motion), the first reset time in a fresh process and the
reset time into another house, with their targets.
"""

from __future__ import annotations

import argparse

from plugnav.sim.house.bench import format_sim_bench, measure_sim


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="steps to time")
    parser.add_argument("--width", type=int, default=256)
    parser.add_argument("--height", type=int, default=256)
    args = parser.parse_args()
    print(format_sim_bench(measure_sim(args.steps, width=args.width, height=args.height)))


if __name__ == "__main__":
    main()
