"""A matrix of bad inputs across the CLIs: each must exit non-zero with a one-line message that names the file or
field and the fix, and never print a Python traceback. CLIs run in-process (`main(argv)`) and every case fails
before any jit compilation, so the whole module takes seconds."""

import dataclasses
import json
import os
import re
import shutil
import sys

import numpy as np
import pytest

STUDIO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "scenes", "examples", "studio.xml"))
UNWRITABLE = "/proc/tvenet_no_such_dir/out"  # /proc accepts no new folders, even for root


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT (NaN warnings) into the working directory


def run_cli(main, argv, capsys):
    try:
        code = main(argv)
    except SystemExit as e:  # argparse errors
        code = e.code
    _, err = capsys.readouterr()
    return code, err


def check_error(code, err, *expect):
    """Non-zero exit, no traceback, and the last stderr line (the error) holds every `expect` (case-insensitive)."""
    assert code not in (0, None), err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines, "no error message on stderr"
    msg = lines[-1]
    assert len(msg) < 600, f"error message too long ({len(msg)} chars): {msg[:300]}..."
    for e in expect:
        assert re.search(e, msg, re.IGNORECASE), f"{e!r} not in {msg!r}"
    return msg


def _scene_with(tmp_path, old, new, name="bad.xml"):
    text = open(STUDIO).read()
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return str(path)


WALL = 'name="wall_0" type="box" pos="0 -2 1.25" size="2.55 0.05 1.25"'


# ---------------------------------------------------------------------------------------------- train.run: config

CONFIG_CASES = [
    ("noise_scale=1e999", ["noise_scale", "finite", "--set"]),
    ("ppo_local.lr=1e999", ["ppo_local.lr", "finite", "--set"]),
    ("ppo_local.lr=0", ["ppo_local.lr", "> 0", "--set"]),
    ("ppo_global.lr=-1e-4", ["ppo_global.lr", "> 0"]),
    ("mapper.lr=nan", ["mapper.lr", "expected a number"]),
    ("aux.lr=0", ["aux.lr", "> 0"]),
    ("num_envs=0", ["num_envs", ">= 1", "--set"]),
    ("num_envs=-4", ["num_envs", ">= 1"]),
    ("num_envs=1e12", ["num_envs", "too large"]),
    ("local_steps=0", ["local_steps", ">= 1"]),
    ("episode_steps=0", ["episode_steps", ">= 1"]),
    ("scenes.train_count=0", ["scenes.train_count", ">= 1"]),
    ("scenes.val_count=-1", ["scenes.val_count", ">= 1"]),
    ("checkpoint_every=0", ["checkpoint_every", ">= 1"]),
    ("keep_checkpoints=0", ["keep_checkpoints", ">= 1"]),
    ("ppo_local.gamma=1.5", ["ppo_local.gamma", r"\[0, 1\]"]),
    ("ppo_global.lam=-0.1", ["ppo_global.lam", r"\[0, 1\]"]),
    ("ppo_local.epochs=0", ["ppo_local.epochs", ">= 1"]),
    ("ppo_local.clip=0", ["ppo_local.clip", "> 0"]),
    ("ppo_local.entropy_coef=-1", ["ppo_local.entropy_coef", ">= 0"]),
    ("nets.pose.dropout=1.0", ["nets.pose.dropout", r"\[0, 1\)"]),
    ("env.robot.hfov_deg=200", ["env.robot.hfov_deg", "180"]),
    ("env.image_size=0", ["env.image_size", ">= 1"]),
    ("env.physics.timestep=0", ["env.physics.timestep", "> 0"]),
    ("maps.res=0", ["maps.res", "> 0"]),
    ("rewards.coverage=1e999", ["rewards.coverage", "finite"]),
    ("scenes.min_rooms=3", ["scenes.min_rooms", "max_rooms"]),
    ("scenes.max_area=1e999", ["scenes.max_area", "finite"]),
    ("seed=-1", ["seed", "2\\*\\*32"]),
    ("mapper.tmf.min_updates=1000", ["mapper.tmf.min_updates", "start_updates"]),
    ("mapper.batch_size=0", ["mapper.batch_size", ">= 1"]),
    ("aux.batch_size=0", ["aux.batch_size", ">= 1"]),
    ("eval.episodes=0", ["eval.episodes", ">= 1"]),
    ("nets.pose.channels=(1e999,16,8)", ["nets.pose.channels", "finite|widths"]),
    ("ppo_locl.lr=1e-4", ["ppo_locl", "did you mean ppo_local"]),
    ("nets.pose.map_sise=3", ["nets.pose.map_sise", "did you mean nets.pose.map_size"]),
    ("ppo_local.lr", ["ppo_local.lr", "key=value"]),
    ("maps.register_mode=sum", ["maps.register_mode", "'max' or 'avg'"]),
]


@pytest.mark.parametrize("override,expect", CONFIG_CASES, ids=[c[0] for c in CONFIG_CASES])
def test_train_run_rejects_bad_config_values(override, expect, tmp_path, capsys):
    from train.run import main

    workdir = tmp_path / "w"
    code, err = run_cli(main, ["--config", "debug", "--set", override, "--workdir", str(workdir)], capsys)
    check_error(code, err, *expect)
    assert not workdir.exists()  # nothing is written for a refused config


def test_train_run_rejects_unknown_preset(tmp_path, capsys):
    from train.run import main

    code, err = run_cli(main, ["--config", "nope", "--workdir", str(tmp_path / "w")], capsys)
    check_error(code, err, "--config", "choose one of")


# ---------------------------------------------------------------------------------------------- train.run: workdir


def _fake_run(workdir, cfg, step=3):
    """A workdir as training leaves it, as far as the checks before training look (no arrays)."""
    from tvenet_jax.training import config as C

    (workdir / "checkpoints" / str(step)).mkdir(parents=True)
    C.save_json(cfg, workdir / "checkpoints" / "config.json")
    C.save_json(cfg, workdir / "config.json")
    (workdir / "metrics.jsonl").write_text('{"step": 1}\n')


def _debug_cfg(overrides=()):
    from train.run import load_config

    return load_config("debug", list(overrides))


def test_used_workdir_without_resume_is_refused_and_untouched(tmp_path, capsys):
    from train.run import main

    _fake_run(tmp_path, _debug_cfg(["seed=5"]))
    before = (tmp_path / "config.json").read_text()
    code, err = run_cli(main, ["--config", "debug", "--workdir", str(tmp_path)], capsys)
    check_error(code, err, str(tmp_path), "--resume", "--overwrite")
    assert (tmp_path / "config.json").read_text() == before
    assert (tmp_path / "metrics.jsonl").read_text() == '{"step": 1}\n'


def test_workdir_with_only_metrics_is_refused(tmp_path, capsys):
    from train.run import main

    (tmp_path / "metrics.jsonl").write_text('{"step": 0}\n')
    code, err = run_cli(main, ["--config", "debug", "--workdir", str(tmp_path)], capsys)
    check_error(code, err, "metrics.jsonl", "--resume")


def test_resume_of_another_architecture_keeps_config_json(tmp_path, capsys):
    from train.run import main

    _fake_run(tmp_path, _debug_cfg(["maps.map_size=256"]))
    before = (tmp_path / "config.json").read_text()
    code, err = run_cli(main, ["--config", "debug", "--resume", "--workdir", str(tmp_path)], capsys)
    check_error(code, err, "another architecture", "maps.map_size", "fresh --workdir")
    assert (tmp_path / "config.json").read_text() == before  # the intact checkpoint still evaluates


def test_resume_with_corrupted_checkpoint_config_is_refused(tmp_path, capsys):
    from train.run import main

    _fake_run(tmp_path, _debug_cfg())
    (tmp_path / "checkpoints" / "config.json").write_text('{"seed": 0, "nets": ')
    code, err = run_cli(main, ["--config", "debug", "--resume", "--workdir", str(tmp_path)], capsys)
    check_error(code, err, r"checkpoints/config\.json", "corrupted")


@pytest.mark.parametrize(
    "argv,expect",
    [
        (["--resume", "--overwrite"], ["--resume and --overwrite"]),
        (["--stop-after", "-1"], ["--stop-after", ">= 0"]),
    ],
    ids=["resume+overwrite", "stop-after"],
)
def test_train_run_bad_flags(argv, expect, tmp_path, capsys):
    from train.run import main

    code, err = run_cli(main, ["--config", "debug", "--workdir", str(tmp_path / "w"), *argv], capsys)
    check_error(code, err, *expect)


def test_workdir_that_is_a_file_or_unwritable(tmp_path, capsys):
    from train.run import main

    f = tmp_path / "file"
    f.write_text("x")
    code, err = run_cli(main, ["--config", "debug", "--workdir", str(f)], capsys)
    check_error(code, err, str(f), "not a folder")
    code, err = run_cli(main, ["--config", "debug", "--workdir", UNWRITABLE], capsys)
    check_error(code, err, "--workdir", "cannot write", "writable")


# ---------------------------------------------------------------------------------------------- train.evaluate


EVAL_CASES = [
    (["--out", UNWRITABLE], ["--out", "cannot write", "writable"]),
    (["--episodes", "0"], ["--episodes", ">= 1"]),
    (["--steps", "50", "--every", "7"], ["--every", "divide --steps"]),
    (["--noise-scale", "nan"], ["--noise-scale", "finite"]),
    (["--noise-scale", "inf"], ["--noise-scale", "finite"]),
    (["--min-area", "inf"], ["--min-area", "finite"]),
    (["--batch", "0"], ["--batch", ">= 1"]),
]


@pytest.mark.parametrize("argv,expect", EVAL_CASES, ids=[" ".join(c[0]) for c in EVAL_CASES])
def test_evaluate_rejects_bad_arguments(argv, expect, tmp_path, capsys):
    from train.evaluate import main

    base = ["--agent", "random", "--scene", STUDIO, "--out", str(tmp_path / "o"), "--steps", "50"]
    code, err = run_cli(main, base + argv, capsys)
    check_error(code, err, *expect)


def test_evaluate_out_that_is_a_file(tmp_path, capsys):
    from train.evaluate import main

    f = tmp_path / "file"
    f.write_text("x")
    code, err = run_cli(main, ["--agent", "random", "--scene", STUDIO, "--out", str(f)], capsys)
    check_error(code, err, str(f), "not a folder")


@pytest.mark.parametrize("which", ["missing", "nan"])
def test_evaluate_bad_scene(which, tmp_path, capsys):
    from train.evaluate import main

    scene = (
        str(tmp_path / "nope.xml")
        if which == "missing"
        else _scene_with(tmp_path, WALL, WALL.replace("0 -2", "nan -2"))
    )
    code, err = run_cli(main, ["--agent", "random", "--scene", scene, "--out", str(tmp_path / "o")], capsys)
    check_error(code, err, re.escape(scene), "scene|finite")


# ---------------------------------------------------------------------------------------------- scenes.validate

VALIDATE_CASES = [
    ("nan-pos", WALL, WALL.replace('pos="0 -2', 'pos="nan -2'), ["wall_0", "pos", "NaN or infinite", "finite"]),
    ("inf-size", WALL, WALL.replace('size="2.55', 'size="inf'), ["wall_0", "size", "finite"]),
    ("nan-quat", WALL, WALL + ' quat="nan 0 0 1"', ["wall_0", "quat", "finite"]),
    ("not-xml", "<mujoco", "<<mujoco", ["MuJoCo could not load", "fix the XML"]),
]


@pytest.mark.parametrize("case,old,new,expect", VALIDATE_CASES, ids=[c[0] for c in VALIDATE_CASES])
def test_scenes_validate_rejects(case, old, new, expect, tmp_path, capsys):
    from scenes.validate import main

    path = _scene_with(tmp_path, old, new)
    code, err = run_cli(main, [path], capsys)
    check_error(code, err, re.escape(path), *expect)


def test_scenes_validate_missing_file(tmp_path, capsys):
    from scenes.validate import main

    code, err = run_cli(main, [str(tmp_path / "none.xml")], capsys)
    check_error(code, err, "none.xml", "file not found")


# ---------------------------------------------------------------------------------------------- scenes.generate

GEN_CASES = [
    (["--out", UNWRITABLE], ["--out", "cannot write"]),
    (["--max-area", "inf"], ["--max-area", "finite"]),
    (["--min-area", "nan"], ["--min-area", "finite"]),
    (["--count", "-1"], ["--count", ">= 0"]),
    (["--min-rooms", "3", "--max-rooms", "2"], ["min_rooms", "max_rooms"]),
    (["--max-geoms", "2"], ["max_geoms", "at least 8"]),
    (["--split", "nope"], ["--split", "invalid choice"]),
]


@pytest.mark.parametrize("argv,expect", GEN_CASES, ids=[" ".join(c[0]) for c in GEN_CASES])
def test_scenes_generate_rejects(argv, expect, tmp_path, capsys):
    from scenes.generate import main

    base = ["--split", "train", "--count", "1", "--out", str(tmp_path / "s"), "--no-preview"]
    code, err = run_cli(main, base + argv, capsys)
    check_error(code, err, *expect)


# ---------------------------------------------------------------------------------------------- export


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """An intact tiny checkpoint (steps 1, 2) and one whose local policy is all NaN (no training, no jit)."""
    import flax.struct
    import jax
    from train_tiny import tiny_config

    from tvenet_jax.agents.tvenet import Nets
    from tvenet_jax.training.checkpoint import Checkpointer

    @flax.struct.dataclass
    class Runner:
        variables: dict

    cfg = tiny_config()
    variables = jax.tree_util.tree_map(np.asarray, Nets(cfg.nets).init(jax.random.key(0)))
    good = tmp_path_factory.mktemp("good")
    ck = Checkpointer(good)
    ck.save(1, Runner(variables), cfg)
    ck.save(2, Runner(variables), cfg)
    nan = tmp_path_factory.mktemp("nan")
    bad_vars = {
        **variables,
        "local_policy": jax.tree_util.tree_map(lambda x: np.full_like(x, np.nan), variables["local_policy"]),
    }
    Checkpointer(nan).save(1, Runner(bad_vars), cfg)
    return cfg, good, nan


def _biggest(folder):
    files = [p for p in folder.rglob("*") if p.is_file()]
    return max(files, key=lambda p: p.stat().st_size)


def _truncate(p):
    with open(p, "r+b") as f:
        f.truncate(p.stat().st_size // 2)


def _flip(p):
    b = bytearray(p.read_bytes())
    b[len(b) // 2] ^= 0xFF
    p.write_bytes(bytes(b))


def _other_arch(run):
    cfg = json.loads((run / "checkpoints" / "config.json").read_text())
    cfg["nets"]["local_policy"]["hidden"] = 48
    (run / "checkpoints" / "config.json").write_text(json.dumps(cfg))


DAMAGE = {
    "truncated-array": (
        lambda r: _truncate(_biggest(r / "checkpoints" / "2" / "variables")),
        ["corrupted", "truncated"],
    ),
    "bit-flipped-array": (lambda r: _flip(_biggest(r / "checkpoints" / "2" / "variables")), ["corrupted", "checksum"]),
    "missing-metadata": (
        lambda r: (r / "checkpoints" / "2" / "variables" / "_METADATA").unlink(),
        ["corrupted", "_METADATA", "missing"],
    ),
    "garbled-config": (
        lambda r: (r / "checkpoints" / "config.json").write_text("{not json"),
        ["config.json", "corrupted"],
    ),
    "other-architecture": (_other_arch, ["architecture", "config.json", "local_policy"]),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_export_of_a_damaged_checkpoint(damage, checkpoints, tmp_path, capsys):
    pytest.importorskip("torch")
    from tvenet_jax.export.__main__ import main

    run = tmp_path / "run"
    shutil.copytree(checkpoints[1], run)
    fn, expect = DAMAGE[damage]
    fn(run)
    code, err = run_cli(main, ["--checkpoint", str(run), "--out", str(tmp_path / "out")], capsys)
    msg = check_error(code, err, *expect)
    if damage != "other-architecture":
        assert "architecture" not in msg
    assert not (tmp_path / "out").exists()


def test_export_refuses_non_finite_weights(checkpoints, tmp_path, capsys):
    pytest.importorskip("torch")
    from tvenet_jax.export.__main__ import main

    code, err = run_cli(main, ["--checkpoint", str(checkpoints[2]), "--out", str(tmp_path / "out")], capsys)
    check_error(code, err, "non-finite weights", "local_policy", "earlier --step")
    assert not (tmp_path / "out").exists()


EXPORT_ARG_CASES = [
    ("missing-checkpoint", lambda t, g: ["--checkpoint", str(t / "none"), "--out", str(t / "o")], ["folder not found"]),
    ("out-is-file", lambda t, g: ["--checkpoint", str(g), "--out", str(t / "f")], ["--out", "not a folder"]),
    ("out-not-empty", lambda t, g: ["--checkpoint", str(g), "--out", str(t / "d")], ["--out", "not empty"]),
    ("out-unwritable", lambda t, g: ["--checkpoint", str(g), "--out", UNWRITABLE], ["--out", "cannot write"]),
    ("tol-nan", lambda t, g: ["--checkpoint", str(g), "--out", str(t / "o"), "--tol", "nan"], ["--tol", "finite"]),
    (
        "missing-scene",
        lambda t, g: ["--checkpoint", str(g), "--out", str(t / "o"), "--scene", str(t / "x.xml")],
        ["--scene", "not found"],
    ),
    (
        "frames-0",
        lambda t, g: ["--checkpoint", str(g), "--out", str(t / "o"), "--frames", "0"],
        ["--frames", "at least 1"],
    ),
    ("bad-step", lambda t, g: ["--checkpoint", str(g), "--out", str(t / "o"), "--step", "9"], ["step 9", "pick one"]),
]


@pytest.mark.parametrize("case,make,expect", EXPORT_ARG_CASES, ids=[c[0] for c in EXPORT_ARG_CASES])
def test_export_rejects_bad_arguments(case, make, expect, checkpoints, tmp_path, capsys):
    pytest.importorskip("torch")
    from tvenet_jax.export.__main__ import main

    (tmp_path / "f").write_text("x")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "notes.txt").write_text("mine")
    code, err = run_cli(main, make(tmp_path, checkpoints[1]), capsys)
    check_error(code, err, *expect)
    assert (tmp_path / "d" / "notes.txt").read_text() == "mine"


def test_export_without_torch_names_the_extra(checkpoints, tmp_path, capsys, monkeypatch):
    from tvenet_jax.export.__main__ import main

    monkeypatch.setitem(sys.modules, "torch", None)  # `import torch` raises ImportError
    code, err = run_cli(main, ["--checkpoint", str(checkpoints[1]), "--out", str(tmp_path / "o")], capsys)
    check_error(code, err, "torch", r"pip install 'tvenet_jax\[torch\]'")


def test_export_help_without_torch(monkeypatch, capsys):
    import subprocess

    code = (
        "import sys; sys.modules['torch'] = None; sys.argv = ['x', '--help']; import runpy; "
        "runpy.run_module('tvenet_jax.export', run_name='__main__')"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "--checkpoint" in r.stdout and "Traceback" not in r.stderr


# ---------------------------------------------------------------------------------------------- deploy


def _fake_bundle(folder, ok=True, parity_ok=True, ts=b"not a torchscript file", onnx=b"not an onnx file"):
    """An export folder whose manifest is complete but whose network files are what the test wants."""
    from train_tiny import tiny_config

    from tvenet_jax.deploy.settings import AgentSettings

    cfg = dataclasses.replace(tiny_config(), register_pose="estimated")  # any mode the runtime knows
    folder.mkdir(parents=True, exist_ok=True)
    nets = {}
    for name in ("tfpm", "pose", "global_policy", "local_policy"):
        (folder / f"{name}.ts").write_bytes(ts)
        (folder / f"{name}.onnx").write_bytes(onnx)
        parity = {c: {"ok": True, "max_abs_err": 0.0} for c in ("random", "examples", "torchscript")}
        if not parity_ok and name == "pose":
            parity["examples"] = {"ok": False, "max_abs_err": float("nan")}
        nets[name] = {"files": {"torchscript": f"{name}.ts", "onnx": f"{name}.onnx"}, "parity": parity}
    manifest = {"ok": ok, "networks": nets, "agent": AgentSettings.from_train_config(cfg).to_dict()}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    return folder


DEPLOY_CASES = [
    ("manifest-not-ok", dict(ok=False), [], ["manifest.json", "ok: false", "re-export"]),
    ("parity-failed", dict(parity_ok=False), [], ["manifest.json", "pose examples", "re-export"]),
    ("corrupted-ts", {}, [], [r"tfpm\.ts", "corrupted TorchScript", "re-export"]),
    ("corrupted-onnx", {}, ["--engine", "onnx"], [r"tfpm\.onnx", "corrupted ONNX", "re-export"]),
    ("out-unwritable", {}, ["--out", UNWRITABLE], ["--out", "cannot write", "writable"]),
    ("missing-scene", {}, ["--scene", "/nonexistent/scene.xml"], ["scene.xml", "file not found"]),
    ("noise-nan", {}, ["--noise-scale", "nan"], ["--noise-scale", "finite"]),
    ("threads-0", {}, ["--threads", "0"], ["--threads", ">= 1"]),
    ("steps-0", {}, ["--steps", "0"], ["--steps", "at least 1"]),
]


@pytest.mark.parametrize("case,bundle,argv,expect", DEPLOY_CASES, ids=[c[0] for c in DEPLOY_CASES])
def test_deploy_rejects(case, bundle, argv, expect, tmp_path, capsys):
    pytest.importorskip("torch")
    if case == "corrupted-onnx":
        pytest.importorskip("onnxruntime")
    from tvenet_jax.deploy.__main__ import main

    export = _fake_bundle(tmp_path / "export", **bundle)
    base = ["--backend", "virtual", "--scene", STUDIO, "--export", str(export), "--steps", "2"]
    code, err = run_cli(main, base + argv, capsys)
    check_error(code, err, *expect)


@pytest.mark.parametrize("which", ["nan-scene", "no-export", "garbled-manifest"])
def test_deploy_bad_files(which, tmp_path, capsys):
    pytest.importorskip("torch")
    from tvenet_jax.deploy.__main__ import main

    export = _fake_bundle(tmp_path / "export")
    scene = STUDIO
    expect = []
    if which == "nan-scene":
        scene = _scene_with(tmp_path, WALL, WALL.replace('pos="0 -2', 'pos="nan -2'))
        expect = ["bad.xml", "wall_0", "finite"]
    elif which == "no-export":
        export = tmp_path / "none"
        expect = ["none", "export folder not found", "tvenet_jax.export"]
    else:
        (export / "manifest.json").write_text('{"networks": ')
        expect = ["manifest.json", "corrupted", "re-export"]
    code, err = run_cli(
        main, ["--backend", "virtual", "--scene", scene, "--export", str(export), "--steps", "2"], capsys
    )
    check_error(code, err, *expect)


# ---------------------------------------------------------------------------------------------- training host loop


def test_training_stops_at_the_first_non_finite_loss(tmp_path):
    """The host loop (jitted epoch stubbed out) stops with the metric and epoch named, saving no bad epoch."""
    from types import SimpleNamespace

    from tvenet_jax.training.logger import Logger
    from tvenet_jax.training.session import NonFiniteError, TrainingSession

    cfg = _debug_cfg(["total_steps=500"])
    s = TrainingSession(cfg, tmp_path)
    saved = []
    s.ckpt = SimpleNamespace(
        latest=lambda: saved[-1] if saved else None, save=lambda e, r, c, background=False: saved.append(e),
        finish=lambda: None, dir=tmp_path,
    )
    s.logger = Logger(tmp_path, tensorboard=False)
    s.runner = SimpleNamespace(epoch=0)
    s.params_for_epoch = lambda epoch: None
    s.reset_fn = lambda runner, params: runner

    def epoch_fn(runner, params):
        e = runner.epoch + 1
        loss = float("nan") if e == 3 else 1.0 / e
        return SimpleNamespace(epoch=e), {
            "mapper": {"bce": 0.5},
            "global_return": 0.0,
            "coverage_m2": 1.0,
            "local_ppo": {"loss": loss},
        }

    s.epoch_fn = epoch_fn
    with pytest.raises(NonFiniteError, match=r"epoch 3 .*local_ppo/loss = nan.*last good checkpoint is epoch 2"):
        s.train()
    assert saved == [1, 2]


def test_metrics_with_a_partial_last_line_are_repaired_on_resume(tmp_path, capsys):
    from tvenet_jax.training.logger import Logger

    (tmp_path / "metrics.jsonl").write_text('{"step": 10, "a": 1}\n{"step": 20, "a": 2}\n{"step": 30, "a"')
    Logger(tmp_path, tensorboard=False).truncate_after(20)
    assert (tmp_path / "metrics.jsonl").read_text() == '{"step": 10, "a": 1}\n{"step": 20, "a": 2}\n'
    assert "metrics.jsonl:3: damaged line dropped" in capsys.readouterr().err


def test_resume_falls_back_past_a_damaged_checkpoint(checkpoints, tmp_path, capsys):
    import flax.struct
    import jax

    from tvenet_jax.training.checkpoint import Checkpointer, CorruptedCheckpoint, load_variables

    @flax.struct.dataclass
    class Runner:
        variables: dict

    cfg, good, _ = checkpoints
    run = tmp_path / "run"
    shutil.copytree(good, run)
    _flip(_biggest(run / "checkpoints" / "2" / "runner"))
    ck = Checkpointer(run)
    template = Runner(load_variables(good)[1])
    restored = ck.restore_runner(template, cfg)
    assert ck.restored_step == 1 and ck.steps() == [1]
    err = capsys.readouterr().err
    assert "checkpoint step 2 is damaged" in err and "checksum mismatch" in err and "Traceback" not in err
    assert any((run / "checkpoints_damaged").iterdir())
    for a, b in zip(
        jax.tree_util.tree_leaves(restored.variables), jax.tree_util.tree_leaves(template.variables), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    _flip(_biggest(run / "checkpoints" / "1" / "runner"))
    with pytest.raises(CorruptedCheckpoint, match="no intact checkpoint left"):
        Checkpointer(run).restore_runner(template, cfg)


@pytest.mark.parametrize("case", ["no_folder", "too_big"])
def test_train_run_on_user_scenes_that_cannot_be_used(case, tmp_path, capsys):
    """A scenes.dir that is missing, or whose apartment a map set by hand cannot hold: one line naming the scene
    and the map size that holds it (agents would otherwise drive off their map)."""
    from train.run import main

    folder = tmp_path / "flats"
    if case == "too_big":
        folder.mkdir()
        shutil.copy(os.path.join(os.path.dirname(STUDIO), "flat_a.xml"), folder / "flat_a.xml")  # 9.1 x 7.1 m
    argv = ["--config", "debug", "--set", f"scenes.dir={folder}", "--workdir", str(tmp_path / "w")]
    if case == "too_big":  # set by hand: kept (unset, train.run sizes the map from the folder)
        argv += ["--set", "maps.map_size=128"]
    code, err = run_cli(main, argv, capsys)
    if case == "no_folder":
        check_error(code, err, "scenes.dir", "not a folder")
    else:
        check_error(code, err, "flat_a.xml", "maps.map_size=128", "--set maps.map_size=")
