"""Speed of the embedded simulator: steps per second and reset times, measured in a fresh process.

``measure_sim`` spawns a new interpreter so that "first reset" really is the process's first
(MiniWorld import, GL context, texture and mesh loading, nav grid); targets on a 2-core CPU machine:
>= 200 steps/s at 256 x 256, first reset <= 1.5 s, reset into another house <= 0.3 s.
"""

from __future__ import annotations

import multiprocessing
import os
import statistics
import time

from plugnav.core import Action, AgentSpec, Episode
from plugnav.geometry import yaw_to_quaternion
from plugnav.sim.house.layout import make_plan
from plugnav.sim.house.plan import HousePlan

FIRST_SEED = 0  # the house of the first reset
OTHER_SEEDS = (1, 2, 3, 4, 5)  # houses reset into afterwards, each new to the process
STEP_PATTERN = (Action.MOVE_FORWARD,) * 3 + (Action.TURN_LEFT,) + (Action.MOVE_FORWARD,) * 2 + (Action.TURN_RIGHT,)
TARGETS = {"steps_per_s": 200.0, "first_reset_s": 1.5, "other_house_reset_s": 0.3}


def _episode(plan: HousePlan) -> Episode:
    """Start at the centre of the first room, facing -Z (any free pose will do for timing)."""
    room = plan.rooms[0]
    x, z = (room.min_x + room.max_x) / 2, (room.min_z + room.max_z) / 2
    return Episode(
        episode_id=f"bench-{plan.seed}",
        scene_id=plan.scene_id,
        instruction_text="",
        start_position=(x, 0.0, z),
        start_rotation=yaw_to_quaternion(0.0),
        goal_position=(x, 0.0, z),
    )


def _measure(steps: int, width: int, height: int) -> dict[str, float]:
    from plugnav.sim.house.simulator import HouseSimulator

    spec = AgentSpec(width=width, height=height)
    first_episode = _episode(make_plan(FIRST_SEED))
    start, cpu_start = time.perf_counter(), time.process_time()
    sim = HouseSimulator(spec)
    sim.reset(first_episode)
    first_reset = time.perf_counter() - start
    first_reset_cpu = time.process_time() - cpu_start

    others = []
    for seed in OTHER_SEEDS:
        episode = _episode(make_plan(seed))
        start = time.perf_counter()
        sim.reset(episode)
        others.append(time.perf_counter() - start)

    sim.reset(first_episode)
    start, cpu_start = time.perf_counter(), time.process_time()
    for index in range(steps):
        sim.step(STEP_PATTERN[index % len(STEP_PATTERN)])
    steps_per_s = steps / (time.perf_counter() - start)
    cpu_per_step = (time.process_time() - cpu_start) / steps

    start = time.perf_counter()
    sim.reset(first_episode)  # same house: only the pose changes
    same_house = time.perf_counter() - start
    sim.close()
    return {
        "steps_per_s": steps_per_s,
        "first_reset_s": first_reset,
        "first_reset_cpu_s": first_reset_cpu,
        "cpu_ms_per_step": 1000.0 * cpu_per_step,
        "load_average": os.getloadavg()[0],
        "other_house_reset_s": statistics.median(others),
        "other_house_reset_max_s": max(others),
        "same_house_reset_s": same_house,
        "width": float(width),
        "height": float(height),
        "steps": float(steps),
    }


def measure_sim(steps: int = 1000, *, width: int = 256, height: int = 256) -> dict[str, float]:
    """Time the house simulator in a freshly spawned process (render + motion, no depth).

    Returns:
        ``steps_per_s``, ``first_reset_s`` (construct + first reset in a new process),
        ``other_house_reset_s`` (median over new houses; ``other_house_reset_max_s`` the worst),
        ``same_house_reset_s``, CPU seconds of all threads (``cpu_ms_per_step``, ``first_reset_cpu_s``:
        wall times above mean little on a loaded machine), the 1-minute ``load_average``, and the
        resolution and step count used.
    """
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(_measure, (steps, width, height))


def format_sim_bench(result: dict[str, float]) -> str:
    """Human-readable lines, each with its target where there is one."""
    lines = [f"house simulator, {int(result['width'])}x{int(result['height'])}, {int(result['steps'])} steps:"]
    lines.append(f"  steps/s (render + motion): {result['steps_per_s']:.0f}   (target >= {TARGETS['steps_per_s']:.0f})")
    first = result["first_reset_s"]
    lines.append(f"  first reset:               {first:.2f} s (target <= {TARGETS['first_reset_s']} s)")
    lines.append(
        f"  reset into another house:  {result['other_house_reset_s']:.3f} s median, "
        f"{result['other_house_reset_max_s']:.3f} s worst (target <= {TARGETS['other_house_reset_s']} s)"
    )
    lines.append(f"  reset in the same house:   {result['same_house_reset_s'] * 1000:.1f} ms")
    lines.append(
        f"  CPU time (all threads):    {result['cpu_ms_per_step']:.2f} ms/step, first reset "
        f"{result['first_reset_cpu_s']:.2f} s; load average {result['load_average']:.1f} on {os.cpu_count()} cores"
    )
    return "\n".join(lines)
