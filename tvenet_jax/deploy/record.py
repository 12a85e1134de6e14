"""What a run leaves on disk: the trajectory log and maps ("record") and picture panels ("image write").

<out>/trajectory.jsonl  one JSON line per step (pose, cell, action, distribution, goals, timings)
<out>/maps/NNNNN.npz    ego map (float16 [V, V, 2]) and global map (uint8 [M, M, 2], probability * 255)
<out>/frames/NNNNN.png  RGB | ego map | global map around the robot (north up), with goal and short-term goal
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from tvenet_jax.constants import ACTION_NAMES

PANEL = 256  # side of each picture in the panel (pixels)
_UNKNOWN, _FREE, _OCC = (96, 96, 96), (235, 235, 235), (40, 40, 160)  # BGR


def map_picture(m: np.ndarray) -> np.ndarray:
    """uint8 BGR [H, W, 3] of a float map [H, W, 2]: unknown grey, free light, occupied dark red."""
    out = np.empty(m.shape[:2] + (3,), np.uint8)
    explored, occupied = m[..., 1] > 0.5, m[..., 0] > 0.5
    out[:] = _UNKNOWN
    out[explored & ~occupied] = _FREE
    out[explored & occupied] = _OCC
    return out


class Recorder:
    """Writes a run's record and pictures under `out_dir` (created)."""

    def __init__(self, out_dir: str | Path, crop_cells: int = 160):
        self.out = Path(out_dir)
        (self.out / "maps").mkdir(parents=True, exist_ok=True)
        (self.out / "frames").mkdir(parents=True, exist_ok=True)
        self.crop = crop_cells
        self._log = (self.out / "trajectory.jsonl").open("w")

    def record(self, out, global_map: np.ndarray, extra: dict | None = None) -> None:
        row = {
            "t": out.t,
            "pose": [round(float(v), 5) for v in out.pose],
            "cell": list(out.cell),
            "action": ACTION_NAMES[out.action],
            "probs": [round(float(p), 4) for p in out.probs],
            "value": round(out.value, 4),
            "goal_cell": list(out.goal_cell),
            "new_goal": out.new_goal,
            "stg_xy": [round(float(v), 4) for v in out.plan.stg_xy],
            "plan_found": out.plan.found,
            "rho": round(out.rho, 4),
            "phi": round(out.phi, 4),
            "timings_ms": {k: round(v * 1e3, 3) for k, v in out.timings.items()},
        }
        row.update(extra or {})
        self._log.write(json.dumps(row) + "\n")
        self._log.flush()
        q = np.clip(global_map * 255.0 + 0.5, 0, 255).astype(np.uint8)
        np.savez(self.out / "maps" / f"{out.t:05d}.npz", ego=out.ego.astype(np.float16), global_map=q)

    def panel(self, rgb: np.ndarray, out, global_map: np.ndarray, res: float) -> np.ndarray:
        """uint8 BGR [PANEL, 3 * PANEL, 3]."""
        cam = cv2.resize(
            cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), (PANEL, PANEL), interpolation=cv2.INTER_NEAREST
        )
        ego = cv2.resize(map_picture(out.ego), (PANEL, PANEL), interpolation=cv2.INTER_NEAREST)
        m = global_map.shape[0]
        c = min(self.crop, m)
        i0 = int(np.clip(out.cell[0] - c // 2, 0, m - c))
        j0 = int(np.clip(out.cell[1] - c // 2, 0, m - c))
        crop = map_picture(global_map[i0 : i0 + c, j0 : j0 + c])
        scale = PANEL / c

        def px(i, j):  # map cell -> panel pixel, rows flipped so north is up
            return int((j - j0 + 0.5) * scale), int((c - 1 - (i - i0) + 0.5) * scale)

        big = cv2.resize(crop[::-1], (PANEL, PANEL), interpolation=cv2.INTER_NEAREST)
        half = m * res / 2.0
        sx, sy = out.plan.stg_xy
        cv2.circle(big, px((sy + half) / res - 0.5, (sx + half) / res - 0.5), 4, (0, 160, 0), -1)
        cv2.circle(big, px(*out.goal_cell), 5, (200, 0, 200), 2)
        x0, y0 = px(*out.cell)
        yaw = float(out.pose[2])
        tip = (int(x0 + 12 * np.cos(yaw)), int(y0 - 12 * np.sin(yaw)))
        cv2.arrowedLine(big, (x0, y0), tip, (255, 80, 0), 2, tipLength=0.4)
        panel = np.concatenate([cam, ego, big], axis=1)
        text = (
            f"t={out.t} {ACTION_NAMES[out.action]} (x,y,th)=({out.pose[0]:.2f},{out.pose[1]:.2f},"
            f"{np.degrees(out.pose[2]):.0f}) (m,n)=({out.cell[0]},{out.cell[1]})"
        )
        cv2.putText(panel, text, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 255, 255), 1, cv2.LINE_AA)
        return panel

    def write_image(self, rgb: np.ndarray, out, global_map: np.ndarray, res: float) -> None:
        cv2.imwrite(str(self.out / "frames" / f"{out.t:05d}.png"), self.panel(rgb, out, global_map, res))

    def close(self) -> None:
        self._log.close()
