"""`python -m tvenet_jax.export`: a checkpoint becomes .pt / .onnx / .ts files with Flax parity, and the
runtime runs each of them (the `.pt` state dicts in its torch mirrors, also with jax, flax and mujoco unavailable);
bad folders and architecture mismatches are clear errors."""

import json
import shutil

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("onnxruntime")

from test_deploy import tiny_train_config  # noqa: E402

NETS = ("tfpm", "pose", "global_policy", "local_policy")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A checkpoint of freshly initialised tiny networks in the layout training writes (Checkpointer.save)."""
    import flax.struct
    import jax

    from tvenet_jax.agents.tvenet import Nets
    from tvenet_jax.training.checkpoint import Checkpointer

    @flax.struct.dataclass
    class Runner:  # Checkpointer.save stores the runner and its `variables`; load_variables reads the latter
        variables: dict

    cfg = tiny_train_config()
    variables = Nets(cfg.nets).init(jax.random.key(0))
    workdir = tmp_path_factory.mktemp("run")
    Checkpointer(workdir).save(7, Runner(variables), cfg)
    return cfg, variables, workdir


@pytest.fixture(scope="module")
def exported(checkpoint, tmp_path_factory):
    import contextlib
    import io

    from tvenet_jax.export.__main__ import main

    out = tmp_path_factory.mktemp("export")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["--checkpoint", str(checkpoint[2]), "--out", str(out), "--frames", "2"])
    return code, buf.getvalue(), out


def test_export_writes_files_settings_and_parity(checkpoint, exported):
    from tvenet_jax.deploy.settings import AgentSettings

    cfg, _, _ = checkpoint
    code, stdout, out = exported
    assert code == 0, stdout
    assert "export: ok" in stdout
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["networks"]) == sorted(NETS)
    for name in NETS:
        entry = manifest["networks"][name]
        for f in entry["files"].values():
            assert (out / f).is_file() and (out / f).stat().st_size > 0
        assert set(entry["files"]) == {"state_dict", "onnx", "torchscript"}
        for check in ("random", "examples"):
            assert entry["parity"][check]["ok"] and entry["parity"][check]["max_abs_err"] <= 1e-4
            assert {"torch", "onnx"} <= set(entry["parity"][check])
            assert entry["parity"]["torchscript"]["vs_torch"][check] <= 1e-5  # tracing is exact
        assert (
            entry["parity"]["torchscript"]["ok"] and entry["parity"]["torchscript"]["vs_flax_bound"] <= 1e-4
        )
        assert entry["parity"]["examples"]["batch"] == 2  # the two rendered frames
    gate = float(np.asarray(checkpoint[1]["pose_gate"]))
    assert AgentSettings.from_dict(manifest["agent"]) == AgentSettings.from_train_config(cfg, pose_gate=gate)
    # 'gated' travels with the checkpoint's trained gate, so the runtime weighs the correction as the JAX agent
    assert (manifest["agent"]["agent"]["register_pose"], manifest["agent"]["pose_gate"]) == (cfg.register_pose, gate)
    assert manifest["checkpoint"]["step"] == 7
    assert manifest["sim"]["image_size"] == cfg.env.image_size
    assert manifest["parity_frames"]["count"] == 2


def test_runtime_agent_runs_the_export_like_the_mirrors(checkpoint, exported):
    """The runtime RobotAgent's step (input preparation, TorchScript calls, argument order) gives the outputs of
    the checkpoint's torch mirrors, which `export_all` checked against Flax (on these frames and others)."""
    import torch

    from tvenet_jax.deploy.runtime import RobotAgent
    from tvenet_jax.export.convert import load_torch

    cfg, variables, _ = checkpoint
    _, _, out = exported
    agent = RobotAgent(out, num_threads=1)
    frames = np.load(out / "parity_frames.npz")["rgb"]
    assert frames.shape == (2, cfg.env.image_size, cfg.env.image_size, 3) and frames.dtype == np.uint8
    assert frames.std() > 5  # a rendered scene, not a blank image
    rgb = frames[1]
    x = torch.from_numpy(rgb.astype(np.float32).transpose(2, 0, 1)[None] / 255.0)
    step = agent.step(rgb)
    with torch.no_grad():
        ego = load_torch("tfpm", variables["mapper"], cfg.nets)(x)[0][0].numpy().transpose(1, 2, 0)
        logits, _, h = load_torch("local_policy", variables["local_policy"], cfg.nets)(
            x,
            torch.tensor([step.rho]),
            torch.tensor([step.phi]),
            torch.tensor([0], dtype=torch.int32),
            torch.zeros(1, cfg.nets.local_policy.hidden),
        )
    np.testing.assert_allclose(step.ego, ego, atol=1e-5)
    np.testing.assert_allclose(agent.h, h.numpy(), atol=1e-5)
    probs = torch.softmax(logits[0, :3].double(), 0).numpy()  # STOP is masked (allow_stop=False)
    np.testing.assert_allclose(step.probs[:3], probs, atol=1e-5)
    assert step.probs[3] == 0.0 and step.action != 3
    assert (agent.global_map[..., 1] > 0).any()  # the ego map was registered
    # the same agent on the ONNX files (onnxruntime) and on the `.pt` state dicts in the runtime's torch mirrors
    for engine, tol in (("onnx", 1e-4), ("torch", 1e-5)):
        other = RobotAgent(out, engine=engine, num_threads=1).step(rgb)
        np.testing.assert_allclose(other.ego, step.ego, atol=tol, err_msg=engine)
        np.testing.assert_allclose(other.probs, step.probs, atol=tol, err_msg=engine)
        assert other.goal_cell == step.goal_cell and other.plan.stg_cell == step.plan.stg_cell, engine


def test_state_dicts_run_without_jax_flax_mujoco(checkpoint, exported, tmp_path):
    """A fresh interpreter that cannot import jax, flax or mujoco loads the `.pt` state dicts into the runtime's
    torch mirrors (built from the manifest's agent config) and steps the agent through the parity frames; its
    outputs equal the Flax-converted mirrors' (checked against Flax by the export) and the TorchScript agent's."""
    import subprocess
    import sys

    import torch
    from test_layers import BLOCKER

    from tvenet_jax.deploy.runtime import RobotAgent
    from tvenet_jax.export.convert import load_torch

    cfg, variables, _ = checkpoint
    _, _, out = exported
    result = tmp_path / "steps.npz"
    code = BLOCKER + f"""
import sys
import numpy as np
from tvenet_jax.deploy.runtime import RobotAgent
agent = RobotAgent({str(out)!r}, engine="torch", num_threads=1)
frames = np.load({str(out / "parity_frames.npz")!r})["rgb"]
steps = [agent.step(f) for f in frames]
np.savez({str(result)!r}, ego=np.stack([s.ego for s in steps]), probs=np.stack([s.probs for s in steps]),
         pose=np.stack([s.pose for s in steps]), stg=np.stack([s.plan.stg_xy for s in steps]))
bad = sorted(m for m in sys.modules if m.split(".")[0] in ("jax", "flax", "mujoco"))
assert not bad, bad
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    got = np.load(result)
    frames = np.load(out / "parity_frames.npz")["rgb"]
    x = torch.from_numpy(frames.astype(np.float32).transpose(0, 3, 1, 2) / 255.0)
    with torch.no_grad():
        ego = load_torch("tfpm", variables["mapper"], cfg.nets)(x)[0].numpy().transpose(0, 2, 3, 1)
    np.testing.assert_allclose(got["ego"], ego, atol=1e-5)
    ref_agent = RobotAgent(out, num_threads=1)  # TorchScript
    ref = [ref_agent.step(f) for f in frames]
    np.testing.assert_allclose(got["probs"], np.stack([r.probs for r in ref]), atol=1e-5)
    np.testing.assert_allclose(got["pose"], np.stack([r.pose for r in ref]), atol=1e-6)
    np.testing.assert_allclose(got["stg"], np.stack([r.plan.stg_xy for r in ref]), atol=1e-9)


def test_state_dict_of_another_architecture_is_a_clear_error(exported, tmp_path):
    from tvenet_jax.deploy.runtime import RobotAgent

    _, _, out = exported
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    shutil.copy(bad / "tfpm.pt", bad / "pose.pt")  # the mapper's weights where the pose estimator's belong
    with pytest.raises(ValueError, match=r"pose\.pt: cannot load the state dict of 'pose'.*re-export"):
        RobotAgent(bad, engine="torch", num_threads=1)


def test_runtime_settings_carry_the_pose_gate():
    from tvenet_jax.core.pose_rule import correction_weight
    from tvenet_jax.export.__main__ import pose_gate_of, runtime_settings

    cfg = tiny_train_config()
    assert cfg.register_pose == "gated"
    assert pose_gate_of({}) is None
    for gate in (0.0, 1.0):
        assert pose_gate_of({"pose_gate": np.float32(gate)}) == gate
        s = runtime_settings(cfg, pose_gate_of({"pose_gate": np.float32(gate)}))
        assert s.pose_gate == gate and s.correction_weight == correction_weight("gated", np.float32(gate))
    assert runtime_settings(cfg, None).correction_weight == 0.0  # no gate in the checkpoint: odometry, as in JAX


def test_missing_folder_is_a_clear_error(tmp_path, capsys):
    from tvenet_jax.export.__main__ import main

    missing = tmp_path / "no_such_run"
    assert main(["--checkpoint", str(missing), "--out", str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err
    assert str(missing) in err and "not found" in err


def test_other_architecture_and_parity_failures_are_errors(checkpoint, tmp_path, capsys):
    import dataclasses

    from tvenet_jax.export.__main__ import main
    from tvenet_jax.training import config as C

    cfg, _, workdir = checkpoint
    other = tmp_path / "other"
    shutil.copytree(workdir, other)
    nets = dataclasses.replace(cfg.nets, local_policy=dataclasses.replace(cfg.nets.local_policy, hidden=48))
    C.save_json(dataclasses.replace(cfg, nets=nets), other / "checkpoints" / "config.json")
    assert main(["--checkpoint", str(other), "--out", str(tmp_path / "o1")]) == 1
    err = capsys.readouterr().err
    assert str(other) in err and "architecture" in err

    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["--checkpoint", str(empty), "--out", str(tmp_path / "o2")]) == 1
    assert "no config.json" in capsys.readouterr().err


@pytest.mark.slow
def test_parity_above_the_tolerance_fails_the_export(checkpoint, tmp_path, capsys):
    from tvenet_jax.export.__main__ import main

    assert (
        main(["--checkpoint", str(checkpoint[2]), "--out", str(tmp_path), "--frames", "1", "--tol", "1e-12"])
        == 1
    )
    err = capsys.readouterr().err
    assert "parity check failed" in err and "1e-12" in err
