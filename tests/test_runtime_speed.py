"""The runtime's vectorised hot paths give the pictures of their plain formulas (bitwise), and int8 export."""

import numpy as np
import pytest

from tvenet_jax.core.config import MapConfig
from tvenet_jax.core.frames import body_to_ego_cell, cell_to_world, world_to_body, world_to_cell_index
from tvenet_jax.core.sampling import sample_bilinear
from tvenet_jax.deploy import mapping


def _bilinear_reference(img, ij):
    """The plain formula: four taps, each masked where it falls outside the image."""
    h, w = img.shape[:2]
    i0, j0 = np.floor(ij[..., 0]), np.floor(ij[..., 1])
    fi, fj = (ij[..., 0] - i0).astype(np.float32), (ij[..., 1] - j0).astype(np.float32)
    i0, j0 = i0.astype(np.int64), j0.astype(np.int64)
    out = np.zeros(ij.shape[:-1] + img.shape[2:], np.float32)
    for di, wi in ((0, 1.0 - fi), (1, fi)):
        for dj, wj in ((0, 1.0 - fj), (1, fj)):
            ii, jj = i0 + di, j0 + dj
            ok = (ii >= 0) & (ii < h) & (jj >= 0) & (jj < w)
            weight = np.where(ok, wi * wj, 0.0).astype(np.float32)
            out += weight[..., None] * img[np.clip(ii, 0, h - 1), np.clip(jj, 0, w - 1)]
    return out


def test_sample_bilinear_is_the_masked_formula():
    rng = np.random.default_rng(0)
    img = rng.random((20, 24, 2)).astype(np.float32)
    ij = rng.uniform(-5, 30, (300, 2))
    ij[:10] = np.floor(ij[:10])  # on cell centres
    np.testing.assert_array_equal(sample_bilinear(img, ij), _bilinear_reference(img, ij))


def test_sample_bilinear_on_jax_arrays_is_the_numpy_one_and_keeps_the_dtype():
    import jax.numpy as jnp

    rng = np.random.default_rng(1)
    img = rng.random((20, 24, 2)).astype(np.float32)
    ij = rng.uniform(-5, 30, (300, 2)).astype(np.float32)
    out = sample_bilinear(jnp.asarray(img), jnp.asarray(ij))
    assert out.dtype == jnp.float32 and out.shape == (300, 2)
    np.testing.assert_allclose(np.asarray(out), _bilinear_reference(img, ij), atol=1e-6)
    half = sample_bilinear(jnp.asarray(img, jnp.bfloat16), jnp.asarray(ij))
    assert half.dtype == jnp.bfloat16
    np.testing.assert_allclose(np.asarray(half, np.float32), _bilinear_reference(img, ij), atol=2e-2)


@pytest.mark.parametrize("ego_size", [32, 64])
def test_ego_window_equals_the_full_window(ego_size):
    maps = MapConfig(map_size=240, ego_size=ego_size)
    rng = np.random.default_rng(ego_size)
    w, m = maps.ego.window, maps.map_size
    for k in range(40):
        edge = k % 4 == 0  # near the map border the window is clipped
        xy = rng.uniform(-1, 1, 2) * (m * maps.res / 2 - (0.3 if edge else 3.0))
        pose = np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi)])
        ego = rng.random((ego_size, ego_size, 2)).astype(np.float32)
        win, (i0, j0) = mapping.ego_window(ego, pose, maps)
        corner = np.clip(world_to_cell_index(pose[:2], maps.mapg) - w // 2, 0, m - w)
        ii, jj = np.meshgrid(corner[0] + np.arange(w), corner[1] + np.arange(w), indexing="ij")
        body = world_to_body(pose, cell_to_world(np.stack([ii, jj], axis=-1), maps.mapg))
        full = _bilinear_reference(ego, body_to_ego_cell(body, maps.ego))
        assert (i0, j0) == tuple(int(c) for c in corner)
        np.testing.assert_array_equal(win, full)


def test_int8_quantize_export(tmp_path):
    torch = pytest.importorskip("torch")
    ort = pytest.importorskip("onnxruntime")
    onnx = pytest.importorskip("onnx")
    import json

    from tvenet_jax.deploy.quantize import mask_iou, quantize_export

    torch.manual_seed(0)
    net = torch.nn.Sequential(
        torch.nn.Conv2d(3, 8, 3, padding=1), torch.nn.ReLU(), torch.nn.Conv2d(8, 2, 3, padding=1), torch.nn.Sigmoid()
    ).eval()
    x = torch.rand(1, 3, 16, 16)
    torch.onnx.export(net, (x,), str(tmp_path / "tiny.onnx"), input_names=["in0"], output_names=["out0"], dynamo=False)
    manifest = {"networks": {"tiny": {"files": {"onnx": "tiny.onnx"}}}}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    rng = np.random.default_rng(0)
    frames = [rng.random((1, 3, 16, 16), dtype=np.float32) for _ in range(12)]
    assert quantize_export(tmp_path, {"tiny": [(f,) for f in frames[:8]]}) == {"tiny": "tiny.int8.onnx"}
    files = json.loads((tmp_path / "manifest.json").read_text())["networks"]["tiny"]["files"]
    assert files == {"onnx": "tiny.int8.onnx", "onnx_float": "tiny.onnx"}
    q = ort.InferenceSession(str(tmp_path / files["onnx"]), providers=["CPUExecutionProvider"])
    assert any(n.op_type == "QuantizeLinear" for n in onnx.load(str(tmp_path / files["onnx"])).graph.node)
    for f in frames[8:]:
        want = net(torch.from_numpy(f)).detach().numpy()
        got = q.run(None, {"in0": f})[0]
        assert np.abs(got - want).max() < 0.05
        assert mask_iou(got, want) > 0.9
    assert mask_iou(np.zeros(3), np.zeros(3)) == 1.0
