"""Map colouring (north-up flip, thresholds, markers), tiling and video writing of render/video.py."""

import cv2
import numpy as np
import pytest

from tvenet_jax.maps.frames import MapGeometry
from tvenet_jax.render import video
from tvenet_jax.render.video import (
    FREE_RGB,
    GOAL_RGB,
    OCCUPIED_RGB,
    ROBOT_RGB,
    TRAJECTORY_RGB,
    UNKNOWN_RGB,
    ego_to_rgb,
    map_to_rgb,
    tile,
    write_video,
)


def _labels_4x5():
    lab = np.zeros((4, 5), np.uint8)  # row i grows with y (north)
    lab[0, :] = 1  # southern row free
    lab[0, 0] = 2  # south-west corner occupied
    lab[3, 4] = 2  # north-east corner occupied
    return lab


def test_label_map_colours_and_north_up_flip():
    img = map_to_rgb(_labels_4x5())
    assert img.shape == (4, 5, 3) and img.dtype == np.uint8
    # North (map row 3) is the picture's top row, so the NE corner is top-right and the SW corner bottom-left.
    assert tuple(img[0, 4]) == OCCUPIED_RGB
    assert tuple(img[3, 0]) == OCCUPIED_RGB
    assert all(tuple(img[3, j]) == FREE_RGB for j in range(1, 5))
    assert tuple(img[0, 0]) == UNKNOWN_RGB and tuple(img[1, 2]) == UNKNOWN_RGB


def test_probability_map_thresholds_match_labels():
    lab = _labels_4x5()
    prob = np.zeros((4, 5, 2), np.float32)
    prob[..., 1] = np.where(lab > 0, 0.9, 0.2)  # explored
    prob[..., 0] = np.where(lab == 2, 0.7, 0.3)  # occupied
    prob[2, 2] = (0.9, 0.4)  # occupied-looking but not explored: unknown
    np.testing.assert_array_equal(map_to_rgb(prob), map_to_rgb(lab))
    up = map_to_rgb(prob, scale=3)
    assert up.shape == (12, 15, 3) and tuple(up[0, 14]) == OCCUPIED_RGB and tuple(up[11, 0]) == OCCUPIED_RGB


def test_trajectory_and_goal_are_drawn_at_their_cells():
    lab = np.ones((10, 10), np.uint8)
    img = map_to_rgb(lab, trajectory=[[1, 1], [1, 8]], goal=(8, 5))
    # Map cell (i, j) is picture pixel (9 - i, j).
    assert all(tuple(img[8, j]) == TRAJECTORY_RGB for j in range(1, 9))  # the line along map row 1
    assert tuple(img[1, 5]) == GOAL_RGB
    assert tuple(img[5, 5]) == FREE_RGB
    # World coordinates through a MapGeometry: cell (i, j) centre is (ox + (j + .5) res, oy + (i + .5) res).
    mapg = MapGeometry(10, 0.1, (-1.0, 2.0))
    img_w = map_to_rgb(lab, goal=(-1.0 + 0.55, 2.0 + 0.85), mapg=mapg)
    assert tuple(img_w[1, 5]) == GOAL_RGB
    with pytest.raises(ValueError, match="trajectory"):
        map_to_rgb(lab, trajectory=np.zeros((3, 4)))


def test_ego_map_is_not_flipped_and_marks_the_robot():
    v = 16
    ego = np.zeros((v, v, 2), np.float32)
    ego[0, 0] = (1.0, 1.0)  # farthest ahead, far left: occupied
    ego[1, :, 1] = 1.0  # explored free row
    img = ego_to_rgb(ego)
    assert tuple(img[0, 0]) == OCCUPIED_RGB and tuple(img[1, 5]) == FREE_RGB
    assert tuple(img[v - 1, v // 2]) == ROBOT_RGB and tuple(img[v - 1, 0]) == UNKNOWN_RGB


def test_bad_maps_are_clear_errors():
    with pytest.raises(ValueError, match="labels"):
        map_to_rgb(np.full((3, 3), 5, np.uint8))
    with pytest.raises(ValueError, match="integer labels"):
        map_to_rgb(np.zeros((3, 3), np.float32))
    with pytest.raises(ValueError, match=r"\[M, M, 2\]"):
        map_to_rgb(np.zeros((3, 3, 3), np.float32))


def test_tile_places_images_row_major():
    imgs = [np.full((2, 3, 3), 10 * (k + 1), np.uint8) for k in range(3)]
    grid = tile(imgs, cols=2)
    assert grid.shape == (4, 6, 3)
    assert grid[0, 0, 0] == 10 and grid[0, 3, 0] == 20 and grid[2, 0, 0] == 30
    assert np.all(grid[2:, 3:] == 0)
    assert tile([np.full((2, 3), 7, np.uint8)], cols=1).shape == (2, 3, 3)
    with pytest.raises(ValueError, match="image 1"):
        tile([imgs[0], np.zeros((3, 3, 3), np.uint8)], cols=2)


def _frames(t=6, h=32, w=48):
    f = np.zeros((t, h, w, 3), np.uint8)
    for k in range(t):
        f[k, :, :, 0] = 40 * k  # red ramp over time
        f[k, :, :, 2] = 200
    return f


def test_write_video_round_trip(tmp_path):
    frames = _frames()
    out = write_video(frames, tmp_path / "sub" / "clip.mp4", fps=5)
    assert out == tmp_path / "sub" / "clip.mp4" and out.stat().st_size > 0
    cap = cv2.VideoCapture(str(out))
    back = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        back.append(cv2.cvtColor(f, cv2.COLOR_BGR2RGB))
    assert len(back) == len(frames) and back[0].shape == frames[0].shape
    # Lossy codec: colours (RGB order, not BGR) survive to within a few levels.
    for k in (0, 5):
        np.testing.assert_allclose(back[k].reshape(-1, 3).mean(0), frames[k, 0, 0], atol=8)
    with pytest.raises(ValueError, match="uint8"):
        write_video(frames.astype(np.float32), tmp_path / "x.mp4")


def test_write_video_falls_back_to_png_frames(tmp_path, monkeypatch):
    class NoCodec:
        def __init__(self, *a, **k):
            pass

        def isOpened(self):
            return False

        def release(self):
            pass

    monkeypatch.setattr(video.cv2, "VideoWriter", NoCodec)
    frames = _frames(t=3)
    out = write_video(frames, tmp_path / "clip.mp4")
    assert out == tmp_path / "clip_frames" and sorted(p.name for p in out.iterdir()) == [
        "frame_00000.png",
        "frame_00001.png",
        "frame_00002.png",
    ]
    png = cv2.cvtColor(cv2.imread(str(out / "frame_00002.png")), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(png, frames[2])  # PNG is lossless
