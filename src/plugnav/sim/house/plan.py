"""House plans for the embedded simulator: rooms, doorways and landmarks as plain data (pure numpy).

Coordinates are world metres on the floor plane ``(x, z)``, shared by Habitat and MiniWorld
(both have y up); only headings differ between the two, and that is converted in ``world.py``.
A room spans ``[min_x, max_x] x [min_z, max_z]``; rooms that share a wall are joined by doorways.

``layout.make_plan(seed)`` generates them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

SCENE_PREFIX = "house/"


@dataclass(frozen=True)
class LandmarkKind:
    """A kind of object: its MiniWorld name, size and how instructions call it."""

    kind: str  # MiniWorld mesh name, or "box" / "ball"
    height: float  # metres (MiniWorld scales meshes to this height)
    half_extent: float  # half-side of the square footprint, metres (covers the mesh at any 90° yaw)
    noun: str  # "office desk"; boxes and balls get their colour in front


# Footprints are half the larger horizontal side of each mesh's bounding box at this height
# (measured from miniworld/meshes/*.obj), rounded up.


@dataclass(frozen=True)
class Room:
    min_x: float
    max_x: float
    min_z: float
    max_z: float
    wall_texture: str  # a MiniWorld texture name, e.g. "brick_wall"
    floor_texture: str  # e.g. "floor_tiles_bw"
    ceil_texture: str  # e.g. "ceiling_tiles"
    description: str  # how instructions name it: "the room with brick walls"
    kind: Literal["room", "corridor"] = "room"


@dataclass(frozen=True)
class Doorway:
    room_a: int  # index into HousePlan.rooms
    room_b: int
    axis: Literal["x", "z"]  # "x": the shared wall lies at constant x = `at`; "z": at constant z = `at`
    at: float  # the shared wall's coordinate (metres)
    lo: float  # opening from `lo` to `hi` along the wall (metres), 1.0-1.4 m wide
    hi: float
    height: float  # opening height (metres)

    @property
    def center(self) -> tuple[float, float]:
        mid = 0.5 * (self.lo + self.hi)
        return (self.at, mid) if self.axis == "x" else (mid, self.at)


@dataclass(frozen=True)
class Landmark:
    kind: str  # a MiniWorld mesh name ("barrel", "office_desk", ...) or "box" / "ball"
    color: str | None  # for boxes and balls: red, green, blue, purple, yellow, grey
    room: int  # index into HousePlan.rooms
    x: float  # centre on the floor (metres)
    z: float
    half_extent: float  # collision footprint: a square of this half-side around (x, z), metres
    height: float  # metres
    yaw_rad: float  # orientation, Habitat yaw
    description: str  # how instructions name it: "the red box", "the office desk"


@dataclass(frozen=True)
class HousePlan:
    seed: int
    rooms: tuple[Room, ...]
    doorways: tuple[Doorway, ...]
    landmarks: tuple[Landmark, ...]
    wall_height: float = 2.7

    @property
    def scene_id(self) -> str:
        return scene_id_of(self.seed)

    def room_at(self, x: float, z: float) -> int | None:
        """Index of the room containing ``(x, z)``, or ``None`` outside every room."""
        for index, room in enumerate(self.rooms):
            if room.min_x <= x <= room.max_x and room.min_z <= z <= room.max_z:
                return index
        return None

    def to_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "wall_height": self.wall_height,
            "rooms": [vars(r) | {} for r in self.rooms],
            "doorways": [vars(d) | {} for d in self.doorways],
            "landmarks": [vars(m) | {} for m in self.landmarks],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HousePlan:
        return cls(
            seed=int(data["seed"]),
            wall_height=float(data["wall_height"]),
            rooms=tuple(Room(**r) for r in data["rooms"]),
            doorways=tuple(Doorway(**d) for d in data["doorways"]),
            landmarks=tuple(Landmark(**m) for m in data["landmarks"]),
        )

    def doorways_of(self, room: int) -> tuple[Doorway, ...]:
        """The doorways in the walls of room ``room``."""
        return tuple(d for d in self.doorways if room in (d.room_a, d.room_b))

    def landmarks_in(self, room: int) -> tuple[int, ...]:
        """Indices (into ``landmarks``) of the landmarks standing in room ``room``."""
        return tuple(i for i, m in enumerate(self.landmarks) if m.room == room)

    def bounds(self) -> tuple[float, float, float, float]:
        """``(min_x, max_x, min_z, max_z)`` of the whole house, metres."""
        return (
            min(r.min_x for r in self.rooms),
            max(r.max_x for r in self.rooms),
            min(r.min_z for r in self.rooms),
            max(r.max_z for r in self.rooms),
        )


def scene_id_of(seed: int) -> str:
    return f"{SCENE_PREFIX}{seed}"
