"""Generator configuration (static: every field shapes what a scene may contain)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GenConfig:
    """Settings of `scenes.generate.sample_spec`. Lengths in metres, areas in m^2.

    max_geoms is a hard capacity: a scene never has more geoms (furniture is dropped to fit), so scenes can be
    padded to one `SceneGeoms` capacity.
    """

    min_rooms: int = 1
    max_rooms: int = 8
    min_area: float = 15.0
    max_area: float = 150.0
    room_area: tuple[float, float] = (10.0, 24.0)  # area per room used to pick the apartment size
    min_room_side: float = 2.2
    max_geoms: int = 160
    wall_height: float = 2.5
    wall_thickness: float = 0.1
    door_width: tuple[float, float] = (0.8, 1.0)
    door_height: float = 2.05
    door_margin: float = 0.3  # min distance from a door opening to the end of its shared wall
    door_clearance: float = 0.5  # furniture keeps this far from door openings
    extra_door_prob: float = 0.15  # chance of a door on a non-tree adjacency (loops)
    corridor_prob: float = 0.7  # chance of a corridor layout when there are >= 4 rooms
    corridor_width: tuple[float, float] = (1.1, 1.5)
    max_fill: float = 0.4  # max fraction of a room's interior covered by furniture footprints
    min_passage: float = 0.4  # furniture never cuts the room's free space into parts narrower than this
    item_spacing: float = 0.05  # min gap between furniture items (chairs at tables excepted)
    placement_tries: int = 40
    texture_size: int = 64
    max_lights: int = 3
    grid: float = 0.05  # room coordinates snap to this (the map cell size)

    def __post_init__(self):
        def need(cond: bool, field: str, fix: str):
            if not cond:
                raise ValueError(f"GenConfig.{field}={getattr(self, field)!r} is invalid: {fix}")

        need(1 <= self.min_rooms <= self.max_rooms, "min_rooms", "use 1 <= min_rooms <= max_rooms")
        need(self.max_rooms <= 12, "max_rooms", "use at most 12 rooms")
        need(0 < self.min_area <= self.max_area, "min_area", "use 0 < min_area <= max_area")
        need(0 < self.room_area[0] <= self.room_area[1], "room_area", "use 0 < room_area[0] <= room_area[1]")
        need(self.max_geoms >= 8, "max_geoms", "use at least 8 (floors, walls and ceiling need room)")
        need(0.6 <= self.door_width[0] <= self.door_width[1], "door_width", "use 0.6 <= door_width[0] <= [1]")
        need(self.door_height < self.wall_height, "door_height", "keep doors lower than wall_height")
        need(0.0 <= self.max_fill < 1.0, "max_fill", "use a fraction in [0, 1)")
        need(1 <= self.texture_size <= 128, "texture_size", "use 1..128 pixels")
        need(1 <= self.max_lights <= 8, "max_lights", "use 1..8 lights")
        need(self.grid > 0, "grid", "use a positive snapping step, e.g. 0.05")
