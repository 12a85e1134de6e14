"""Project-wide constants: action ids, semantic classes, physical defaults."""

FORWARD, TURN_LEFT, TURN_RIGHT, STOP = 0, 1, 2, 3
NUM_ACTIONS = 4
ACTION_NAMES = ("FORWARD", "TURN_LEFT", "TURN_RIGHT", "STOP")

FORWARD_STEP_M = 0.25
TURN_STEP_RAD = 0.17453292519943295  # 10 degrees

SEMANTIC_CLASSES = (
    "none",
    "floor",
    "wall",
    "ceiling",
    "door",
    "bed",
    "table",
    "chair",
    "sofa",
    "shelf",
    "cabinet",
    "plant",
    "rug",
    "lamp",
    "clutter",
)
NUM_SEMANTIC_CLASSES = len(SEMANTIC_CLASSES)
CLASS_ID = {name: i for i, name in enumerate(SEMANTIC_CLASSES)}

MAP_CHANNELS = ("occupied", "explored")  # the mapper head's logit channels, in order

# Ground-truth height band for occupancy (paper IV.C.2).
OBSTACLE_LOW_M = 0.2
OBSTACLE_HIGH_M = 1.5
MAP_RES_M = 0.05


def semantic_class_of(geom_name: str | None) -> int:
    """Class id of a scene geom from its name prefix (see docs/CONVENTIONS.md)."""
    if not geom_name:
        return CLASS_ID["clutter"]
    head = geom_name.replace(":", "_").split("_", 1)[0].lower()
    return CLASS_ID.get(head, CLASS_ID["clutter"]) if head not in ("none",) else CLASS_ID["clutter"]
