"""Top-down maps of house plans with PIL: walls, doorways, landmarks, room labels, episodes and paths.

The map is drawn from the plan itself (MiniWorld's own top view leaves walls invisible): +x points
right and -z (Habitat's forward at yaw 0) points up. ``draw_map`` also draws agent paths for the
run report.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from PIL import Image, ImageDraw, ImageFont

from plugnav.core import Episode, Point
from plugnav.geometry import forward_vector, quaternion_to_yaw
from plugnav.sim.house.plan import HousePlan

Color = tuple[int, int, int]
Font = ImageFont.ImageFont | ImageFont.FreeTypeFont

MARGIN_M = 0.6  # empty border around the house (metres)
LEGEND_PX = 26  # height of the legend strip under the map
BACKGROUND: Color = (250, 250, 250)
WALL: Color = (40, 40, 40)
DOOR: Color = (255, 255, 255)
TEXT: Color = (20, 20, 20)
START: Color = (0, 150, 60)
GOAL: Color = (210, 30, 30)
REFERENCE: Color = (40, 90, 220)
# Room fills, cycled by room index: pale and clearly different from one another.
ROOM_FILLS: tuple[Color, ...] = (
    (255, 228, 196),
    (204, 229, 255),
    (214, 245, 214),
    (255, 214, 230),
    (240, 230, 140),
    (221, 204, 255),
    (200, 240, 240),
    (255, 204, 170),
    (230, 230, 230),
)
LANDMARK_COLORS: dict[str, Color] = {
    "red": (220, 40, 40),
    "green": (40, 170, 60),
    "blue": (40, 80, 220),
    "purple": (120, 50, 190),
    "yellow": (235, 200, 0),
    "grey": (110, 110, 110),
}
MESH_LANDMARK: Color = (120, 80, 50)  # meshes (desk, barrel, ...) have no single colour
PATH_COLORS: tuple[Color, ...] = ((255, 140, 0), (160, 0, 200), (0, 160, 180), (120, 120, 0))
LABEL_INSET_PX = 12  # room labels wrap to the room's width less this
_HALO = {"stroke_width": 2, "stroke_fill": (255, 255, 255)}  # white outline keeps labels readable over walls


@dataclass(frozen=True)
class MapPath:
    """A polyline to draw over the map, e.g. an agent's trajectory."""

    points: tuple[Point, ...]
    color: Color | None = None  # None: the next colour of PATH_COLORS
    label: str = ""  # shown in the legend when set
    width_px: int = 3


@dataclass(frozen=True)
class _Frame:
    """World (x, z) metres -> image pixels."""

    min_x: float
    min_z: float
    scale: float  # pixels per metre

    def px(self, x: float, z: float) -> tuple[float, float]:
        return ((x - self.min_x) * self.scale, (z - self.min_z) * self.scale)


def _font(size_px: int) -> Font:
    try:
        return ImageFont.load_default(size=size_px)
    except TypeError:  # Pillow < 10.1 has only the fixed bitmap font
        return ImageFont.load_default()


def _short_label(description: str) -> str:
    # "the room with brick walls" -> "brick walls": room labels must fit inside small rooms.
    text = description.removeprefix("the ")
    for prefix in ("room with ", "corridor with "):
        text = text.removeprefix(prefix)
    return text


def draw_map(
    plan: HousePlan,
    *,
    episode: Episode | None = None,
    paths: Sequence[MapPath] = (),
    size: int = 768,
    legend: Sequence[tuple[str, Color]] = (),
) -> Image.Image:
    """Draw ``plan`` from above, with an episode's start, goal and reference path, and extra paths.

    Args:
        plan: the house.
        episode: when given, its start (disc with a heading arrow), goal (cross), the success circle
            (``episode.success_distance`` around the goal) and the reference path.
        paths: further polylines (agent trajectories), drawn last.
        size: length in pixels of the map's longer side (the legend strip adds ``LEGEND_PX``).
        legend: more legend entries, for what will be drawn over the map later (an agent's path).
    """
    frame = map_frame(plan, size)
    max_x = max(r.max_x for r in plan.rooms) + MARGIN_M
    max_z = max(r.max_z for r in plan.rooms) + MARGIN_M
    scale = frame.scale
    width, height = round((max_x - frame.min_x) * scale), round((max_z - frame.min_z) * scale)
    image = Image.new("RGB", (width, height + LEGEND_PX), BACKGROUND)
    draw = ImageDraw.Draw(image)
    wall_px = max(2, round(0.08 * scale))

    _draw_rooms(draw, plan, frame, wall_px)
    _draw_landmarks(draw, plan, frame)
    _draw_room_labels(draw, plan, frame)
    entries: list[tuple[str, Color]] = []
    if episode is not None:
        _draw_episode(draw, episode, frame)
        entries += [("start", START), ("goal + success radius", GOAL), ("reference path", REFERENCE)]
    for index, path in enumerate(paths):
        color = path.color or PATH_COLORS[index % len(PATH_COLORS)]
        _polyline(draw, frame, path.points, color, path.width_px)
        if path.label:
            entries.append((path.label, color))
    _draw_legend(draw, [*entries, *legend], height, width)
    return image


def map_frame(plan: HousePlan, size: int) -> _Frame:
    """How :func:`draw_map` places the world on its image: ``px = ((x - min_x) * scale, (z - min_z) * scale)``."""
    min_x = min(r.min_x for r in plan.rooms) - MARGIN_M
    max_x = max(r.max_x for r in plan.rooms) + MARGIN_M
    min_z = min(r.min_z for r in plan.rooms) - MARGIN_M
    max_z = max(r.max_z for r in plan.rooms) + MARGIN_M
    return _Frame(min_x, min_z, size / max(max_x - min_x, max_z - min_z))


def _draw_rooms(draw: ImageDraw.ImageDraw, plan: HousePlan, frame: _Frame, wall_px: int) -> None:
    for index, room in enumerate(plan.rooms):
        box = (*frame.px(room.min_x, room.min_z), *frame.px(room.max_x, room.max_z))
        draw.rectangle(box, fill=ROOM_FILLS[index % len(ROOM_FILLS)])
    for room in plan.rooms:
        box = (*frame.px(room.min_x, room.min_z), *frame.px(room.max_x, room.max_z))
        draw.rectangle(box, outline=WALL, width=wall_px)
    for door in plan.doorways:
        # Paint the opening over the wall line, with short jambs so the gap reads as a door.
        if door.axis == "x":
            a, b = frame.px(door.at, door.lo), frame.px(door.at, door.hi)
            offset = (wall_px, 0.0)
        else:
            a, b = frame.px(door.lo, door.at), frame.px(door.hi, door.at)
            offset = (0.0, wall_px)
        draw.line([a, b], fill=DOOR, width=wall_px + 2)
        for end in (a, b):
            draw.line(
                [(end[0] - offset[0], end[1] - offset[1]), (end[0] + offset[0], end[1] + offset[1])], fill=WALL, width=2
            )


def _draw_landmarks(draw: ImageDraw.ImageDraw, plan: HousePlan, frame: _Frame) -> None:
    font = _font(max(9, round(0.2 * frame.scale)))
    for mark in plan.landmarks:
        color = LANDMARK_COLORS.get(mark.color or "", MESH_LANDMARK)
        box = (*frame.px(mark.x - mark.half_extent, mark.z - mark.half_extent),)
        box += frame.px(mark.x + mark.half_extent, mark.z + mark.half_extent)
        if mark.kind == "ball":
            draw.ellipse(box, fill=color, outline=WALL)
        else:
            draw.rectangle(box, fill=color, outline=WALL)
        label = mark.description.removeprefix("the ")
        x, z = frame.px(mark.x, mark.z + mark.half_extent)
        draw.text((x, z + 2), label, fill=TEXT, font=font, anchor="ma", **_HALO)


def _draw_room_labels(draw: ImageDraw.ImageDraw, plan: HousePlan, frame: _Frame) -> None:
    font = _font(max(10, round(0.28 * frame.scale)))
    for index, room in enumerate(plan.rooms):
        text = _wrap(draw, f"{index}: {_short_label(room.description)}", font, (room.max_x - room.min_x) * frame.scale)
        x, z = frame.px((room.min_x + room.max_x) / 2, (room.min_z + room.max_z) / 2)
        draw.multiline_text((x, z), text, fill=TEXT, font=font, anchor="mm", align="center", **_HALO)


def _wrap(
    draw: ImageDraw.ImageDraw, text: str, font: ImageFont.ImageFont | ImageFont.FreeTypeFont, width: float
) -> str:
    """Greedy word wrap to ``width`` pixels (less a small inset)."""
    lines: list[str] = []
    for word in text.split():
        if lines and draw.textlength(f"{lines[-1]} {word}", font=font) <= width - LABEL_INSET_PX:
            lines[-1] = f"{lines[-1]} {word}"
        else:
            lines.append(word)
    return "\n".join(lines)


def _polyline(draw: ImageDraw.ImageDraw, frame: _Frame, points: Sequence[Point], color: Color, width: int) -> None:
    pixels = [frame.px(p[0], p[2]) for p in points]
    if len(pixels) >= 2:
        draw.line(pixels, fill=color, width=width, joint="curve")
    for x, z in pixels[-1:]:
        draw.ellipse((x - width, z - width, x + width, z + width), fill=color)


def _draw_episode(draw: ImageDraw.ImageDraw, episode: Episode, frame: _Frame) -> None:
    _polyline(draw, frame, episode.reference_path, REFERENCE, 3)
    gx, gz = frame.px(episode.goal_position[0], episode.goal_position[2])
    radius = episode.success_distance * frame.scale
    draw.ellipse((gx - radius, gz - radius, gx + radius, gz + radius), outline=GOAL, width=2)
    arm = 0.25 * frame.scale
    draw.line([(gx - arm, gz - arm), (gx + arm, gz + arm)], fill=GOAL, width=4)
    draw.line([(gx - arm, gz + arm), (gx + arm, gz - arm)], fill=GOAL, width=4)
    sx, sz = frame.px(episode.start_position[0], episode.start_position[2])
    disc = 0.18 * frame.scale
    draw.ellipse((sx - disc, sz - disc, sx + disc, sz + disc), fill=START, outline=WALL)
    fx, _, fz = forward_vector(quaternion_to_yaw(episode.start_rotation))
    tip = (sx + fx * 0.7 * frame.scale, sz + fz * 0.7 * frame.scale)
    draw.line([(sx, sz), tip], fill=START, width=4)
    head = 0.2 * frame.scale
    angle = math.atan2(fz, fx)
    for side in (2.6, -2.6):  # arrow head barbs, ~150 degrees off the shaft
        barb = (tip[0] + head * math.cos(angle + side), tip[1] + head * math.sin(angle + side))
        draw.line([tip, barb], fill=START, width=4)


def _draw_legend(draw: ImageDraw.ImageDraw, entries: Sequence[tuple[str, Color]], top: int, width: int) -> None:
    font = _font(13)
    x = 8.0
    middle = top + LEGEND_PX / 2
    for label, color in entries:
        draw.rectangle((x, middle - 5, x + 10, middle + 5), fill=color)
        draw.text((x + 14, middle), label, fill=TEXT, font=font, anchor="lm")
        x += 14 + draw.textlength(label, font=font) + 16
        if x > width:
            break
