"""Top-down preview of a `SceneSpec` drawn with OpenCV (north up): floors by room, walls, doors, furniture."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from scenes.spec import SceneSpec, Wall, class_of

# BGR colours per semantic class.
CLASS_COLOURS = {
    "bed": (190, 120, 230),
    "table": (40, 150, 230),
    "chair": (20, 90, 170),
    "sofa": (200, 90, 70),
    "shelf": (130, 60, 120),
    "cabinet": (110, 130, 60),
    "plant": (60, 170, 60),
    "rug": (190, 200, 150),
    "lamp": (0, 210, 240),
    "clutter": (140, 140, 140),
}
ROOM_COLOURS = {
    "studio": (225, 235, 245),
    "living": (215, 235, 250),
    "bedroom": (240, 225, 235),
    "kitchen": (220, 245, 235),
    "bathroom": (250, 240, 215),
    "study": (225, 240, 225),
    "corridor": (232, 232, 232),
}
WALL_COLOUR, DOOR_COLOUR, TEXT_COLOUR = (45, 45, 45), (0, 120, 255), (20, 20, 20)


def draw_preview(spec: SceneSpec, max_px: int = 720) -> np.ndarray:
    """BGR image uint8[H, W, 3] of the scene seen from above, with a title, legend and 1 m scale bar."""
    (x0, y0, _), (x1, y1, _) = spec.bounds()
    scale = float(np.clip(max_px / max(x1 - x0, y1 - y0), 20.0, 80.0))
    pad, top, legend_w = 16, 34, 120
    title = f"{spec.name}  seed {spec.seed}  {len(spec.rooms)} rooms  {spec.floor_area:.1f} m2"
    title += f"  {spec.num_geoms} geoms"
    title_w = cv2.getTextSize(title, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)[0][0]
    w = max(int(np.ceil((x1 - x0) * scale)) + 2 * pad, title_w + 2 * pad - legend_w)
    h = int(np.ceil((y1 - y0) * scale)) + top + pad + 28
    img = np.full((h, w + legend_w, 3), 255, np.uint8)

    def px(pts) -> np.ndarray:
        a = np.asarray(pts, float)
        return (
            np.stack([pad + (a[:, 0] - x0) * scale, top + (y1 - a[:, 1]) * scale], 1).round().astype(np.int32)
        )

    for r in spec.rooms:
        quad = px([(r.x0, r.y0), (r.x1, r.y0), (r.x1, r.y1), (r.x0, r.y1)])
        cv2.fillConvexPoly(img, quad, ROOM_COLOURS.get(r.kind, (235, 235, 235)))
    furniture = [p for p in spec.primitives if class_of(p.name) in CLASS_COLOURS]
    furniture.sort(key=lambda p: (class_of(p.name) != "rug", p.z_range[1]))
    for p in furniture:
        pts = px(p.footprint())
        colour = CLASS_COLOURS[class_of(p.name)]
        cv2.fillConvexPoly(img, pts, colour, lineType=cv2.LINE_AA)
        cv2.polylines(img, [pts], True, tuple(int(c * 0.6) for c in colour), 1, cv2.LINE_AA)
    for p in spec.primitives:
        if isinstance(p, Wall):
            cv2.fillConvexPoly(img, px(p.footprint()), WALL_COLOUR)
    for d in spec.doorways:
        a, b = (
            ((d.x - 0.5 * d.width, d.y), (d.x + 0.5 * d.width, d.y))
            if d.axis == "x"
            else ((d.x, d.y - 0.5 * d.width), (d.x, d.y + 0.5 * d.width))
        )
        p0, p1 = px([a, b])
        cv2.line(img, tuple(int(v) for v in p0), tuple(int(v) for v in p1), DOOR_COLOUR, 2, cv2.LINE_AA)
    for r in spec.rooms:
        c = px([r.centre])[0]
        label = f"{r.kind} {r.area:.0f}m2"
        (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.38, 1)
        cv2.putText(
            img,
            label,
            (int(c[0] - tw / 2), int(c[1] + th / 2)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.38,
            (90, 90, 90),
            1,
            cv2.LINE_AA,
        )

    cv2.putText(img, title, (pad, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.5, TEXT_COLOUR, 1, cv2.LINE_AA)
    bar_y = h - 14
    cv2.line(img, (pad, bar_y), (pad + int(round(scale)), bar_y), TEXT_COLOUR, 3)
    cv2.putText(
        img,
        "1 m",
        (pad + int(round(scale)) + 6, bar_y + 5),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.4,
        TEXT_COLOUR,
        1,
        cv2.LINE_AA,
    )
    lx, ly = w + 6, top
    for name, colour in [*CLASS_COLOURS.items(), ("wall", WALL_COLOUR), ("door", DOOR_COLOUR)]:
        cv2.rectangle(img, (lx, ly), (lx + 14, ly + 12), colour, -1)
        cv2.putText(img, name, (lx + 20, ly + 11), cv2.FONT_HERSHEY_SIMPLEX, 0.4, TEXT_COLOUR, 1, cv2.LINE_AA)
        ly += 18
    return img


def write_preview(spec: SceneSpec, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), draw_preview(spec)):
        raise OSError(
            f"could not write preview {path}; check the folder is writable and the name ends in .png"
        )
    return path
