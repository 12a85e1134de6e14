"""Host-side orchestration of a training run: scenes, env batch, Aux stage, epochs, checkpoints, final report.

Everything numeric happens in the jitted functions of `training.loop`; this module only moves data, logs and
saves. Scenes are re-assigned to env slots at each episode start (slot i gets train scene (i + episode) mod K), which
is a pure function of the epoch, so a resumed run sees exactly what an uninterrupted one would.
"""

from __future__ import annotations

import dataclasses
import functools
import shutil
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from tvenet_jax.agents.base import gt_ego_map
from tvenet_jax.networks.base import resolve_compute_dtype
from tvenet_jax.networks.global_policy import add_view_channel
from tvenet_jax.sim import actuation
from tvenet_jax.sim.batch import fit_light_slots, make_params, stack_params
from tvenet_jax.sim.env import JetbotEnv, default_randomization, no_randomization
from tvenet_jax.sim.scene_loader import SceneError, load_scene
from tvenet_jax.training import config as C
from tvenet_jax.training.checkpoint import Checkpointer
from tvenet_jax.training.curves import write_run_curves
from tvenet_jax.training.logger import Logger, flatten_metrics
from tvenet_jax.training.loop import make_trainer
from tvenet_jax.training.mapper import train_mapper
from tvenet_jax.training.precompile import BackgroundCompile
from tvenet_jax.training.replay import seed_views
from tvenet_jax.training.scene_set import ensure_scenes, map_fit_problem, map_multiple
from tvenet_jax.training.sharding import replicate, shard_params, shard_runner


class NonFiniteError(RuntimeError):
    """A loss or metric went NaN/inf: training stopped before checkpointing the bad state."""


RUN_FILES = ("checkpoints", "checkpoints_damaged", "metrics.jsonl", "tb", "config.json")


def _saved_steps(ckpt_dir: Path) -> list[int]:
    if not ckpt_dir.is_dir():
        return []
    return sorted(int(p.name) for p in ckpt_dir.iterdir() if p.is_dir() and p.name.isdigit())


def check_workdir(cfg: C.TrainConfig, workdir: Path, resume: bool, overwrite: bool) -> str:
    """Decide what to do with `workdir` before anything is written: 'new' (fresh or --overwrite: the old run's
    files are removed), 'resume', or 'fresh-resume' (--resume found nothing: a new run, said so). Raises
    ConfigError for a used workdir without --resume/--overwrite, or a checkpoint of another architecture."""
    from tvenet_jax.training.checkpoint import architecture_diff

    if workdir.exists() and not workdir.is_dir():
        raise C.ConfigError(f"--workdir {workdir}: is a file, not a folder; choose another --workdir")
    steps = _saved_steps(workdir / "checkpoints")
    used = bool(steps) or (workdir / "metrics.jsonl").is_file()
    if resume and overwrite:
        raise C.ConfigError("--resume and --overwrite contradict each other; pass one of them")
    if not resume:
        if used and not overwrite:
            what = f"checkpoints up to epoch {steps[-1]}" if steps else "metrics.jsonl of an earlier run"
            raise C.ConfigError(
                f"--workdir {workdir}: holds a previous run ({what}); pass --resume to continue it, --overwrite to "
                "replace it, or choose another --workdir"
            )
        return "new"
    if not steps:
        return "fresh-resume"
    saved = C.load_json(workdir / "checkpoints" / "config.json")
    diff = architecture_diff(saved, cfg)
    if diff:
        raise C.ConfigError(
            f"--resume {workdir / 'checkpoints'}: checkpoint was written by another architecture "
            f"({'; '.join(diff[:6])}); use the same config/--set values, or a fresh --workdir"
        )
    return "resume"


def first_non_finite(flat: dict[str, float]) -> str | None:
    """The first NaN/inf entry, losses before other metrics."""
    bad = [k for k, v in flat.items() if not np.isfinite(v)]
    losses = [k for k in bad if "loss" in k or "bce" in k]
    return (losses or bad or [None])[0]


class TrainingSession:
    def __init__(self, cfg: C.TrainConfig, workdir: str | Path):
        self.cfg = cfg
        self.workdir = Path(workdir)  # nothing is written before prepare() accepts the workdir
        self._epoch_compile: BackgroundCompile | None = None  # prepare(compile_ahead=True)'s job

    # -- setup --------------------------------------------------------------------------------------------
    def _scene_params(self, split: str, count: int, randomize: bool):
        cfg = self.cfg
        cache = cfg.scenes.cache_dir or str(self.workdir / "scenes")
        paths = ensure_scenes(cfg.scenes, split, count, cache, cfg.env.max_geoms, cfg.env.max_triangles)
        noise = actuation.locobot_noise(cfg.noise_scale)
        dr = default_randomization() if randomize else no_randomization()
        scenes = [load_scene(p, capacity=cfg.env.max_geoms, robot=cfg.env.robot, triangles=cfg.env.max_triangles)
                  for p in paths]
        # A user's apartments must fit the map; generated ones are sized by the config (the test configs use maps
        # smaller than their apartments on purpose, to stay fast), so those only warn.
        multiple = map_multiple(cfg.nets.global_policy.map_size)
        problem = map_fit_problem(scenes, cfg.maps.map_size, cfg.maps.res, multiple)
        if problem and cfg.scenes.dir:
            raise SceneError(problem)
        if problem:
            print(f"warning: {problem}")
        params = fit_light_slots([make_params(s, cfg.env, noise, dr, seed=i) for i, s in enumerate(scenes)])
        return scenes, params

    def params_for_epoch(self, epoch: int):
        """The stacked env params of the episode containing `epoch` (scene rotation by episode)."""
        episode = (epoch * self.cfg.epoch_steps) // self.cfg.episode_steps
        k = len(self.train_params)
        chosen = [self.train_params[(i + episode) % k] for i in range(self.cfg.num_envs)]
        return shard_params(jax.tree_util.tree_map(jnp.asarray, stack_params(chosen)))

    def prepare(self, resume: bool = False, overwrite: bool = False, init_from: str | Path | None = None,
                compile_ahead: bool = False) -> None:
        """Accept the workdir, load the scenes, compile, and build the runner: restored from the workdir's latest
        checkpoint (`resume`), or new — with its networks from `init_from` (a weights folder or a run; a fresh
        optimizer, replay and schedule, no Aux stage or imitation warm start) or initialised and pretrained.
        `compile_ahead`: compile the epoch program on a thread meanwhile (`train()` waits for it): for a host with
        cores to spare while the accelerator runs the pretraining; on a 2-core CPU the two compete (no gain)."""
        # The config saved with the run says which precision 'auto' chose on this device.
        self.cfg = cfg = dataclasses.replace(self.cfg, precision=resolve_compute_dtype(self.cfg.precision) or "float32")
        if init_from is not None and resume:
            raise C.ConfigError("--init-from starts a new run from given weights; --resume continues the workdir's "
                                "own run: pass one of them")
        start_vars = None if init_from is None else self._start_variables(init_from)
        mode = check_workdir(cfg, self.workdir, resume, overwrite)
        if mode != "resume":  # a new run: the files of an old one (--overwrite, or an unfinished one) go first
            for name in RUN_FILES:
                path = self.workdir / name
                if path.is_dir():
                    shutil.rmtree(path)
                elif path.exists():
                    path.unlink()
        if mode == "fresh-resume":
            print(f"note: --resume: no checkpoint in {self.workdir / 'checkpoints'}; starting a new run at epoch 0")
        try:
            self.workdir.mkdir(parents=True, exist_ok=True)
            C.save_json(cfg, self.workdir / "config.json")
        except OSError as e:
            raise C.ConfigError(
                f"--workdir {self.workdir}: cannot write there ({e.strerror or e}); choose a writable --workdir"
            ) from None
        print(f"devices: {jax.devices()}; network compute: {cfg.precision}")
        self.env = JetbotEnv(cfg.env)
        t = time.time()
        self.train_scenes, self.train_params = self._scene_params("train", cfg.scenes.train_count, cfg.randomize)
        print(f"{len(self.train_scenes)} train scenes ready ({time.time() - t:.1f} s)")
        self.trainer = make_trainer(cfg, self.env)
        self.init_fn = jax.jit(self.trainer.init)
        self.start_fn = jax.jit(self.trainer.start_episodes)  # the first episodes and every reset: one program
        self.epoch_fn = jax.jit(self.trainer.epoch, donate_argnums=0)
        self.ckpt = Checkpointer(self.workdir, keep=cfg.keep_checkpoints)
        params = self.params_for_epoch(0)
        key = jax.random.PRNGKey(cfg.seed)
        # Committed and placed as every later reset's inputs are, so that they share the compiled program.
        first = replicate(self.trainer.first_episode_key(key))
        runner = self.start_fn(shard_runner(self.init_fn(key, params)), params, first)
        self.untrained_variables = jax.tree_util.tree_map(np.asarray, runner.variables)
        # The runner keeps its shapes and placement through restore and pretraining (shard_runner below), so the
        # epoch can compile now, while the checkpoint loads or the pretraining stages run on the accelerator.
        self._epoch_compile = (BackgroundCompile(self.epoch_fn, shard_runner(runner), params, name="epoch")
                               if compile_ahead else None)
        if mode == "resume":
            runner = self.ckpt.restore_runner(runner, cfg)
            step = self.ckpt.restored_step
            print(f"resumed from epoch {step} ({self.ckpt.dir})")
            env_step = step * cfg.epoch_steps * cfg.num_envs
            self.logger = Logger(self.workdir, purge_step=env_step + 1)
            self.logger.truncate_after(env_step)
        elif start_vars is not None:
            self.logger = Logger(self.workdir)
            runner = runner.replace(variables=jax.tree_util.tree_map(
                lambda new, old: jnp.asarray(new, old.dtype), start_vars, runner.variables))
            if cfg.mapper.seed_views:
                rgb, _, ego = self._pretrain_frames(params)
                runner = self._mapper_pretrain(runner.replace(replay=seed_views(runner.replay, rgb, ego)))
            print(f"networks initialised from {init_from} (no Aux stage or imitation warm start)")
        else:
            self.logger = Logger(self.workdir)
            if cfg.aux.enabled or cfg.imitation.warmup_steps or cfg.mapper.seed_views:
                rgb, seg, ego = self._pretrain_frames(params)
                if cfg.mapper.seed_views:
                    runner = runner.replace(replay=seed_views(runner.replay, rgb, ego))
                if cfg.aux.enabled:
                    runner = self._aux_stage(runner, rgb, seg)
                if cfg.imitation.warmup_steps:
                    runner = self._local_warm_start(runner, rgb)
                runner = self._mapper_pretrain(runner)  # (needs seed_views: TrainConfig.validate)
        self.runner = shard_runner(runner)

    def _start_variables(self, init_from):
        """The networks' variables of a weights folder or run, checked against this config's networks."""
        from tvenet_jax.training.checkpoint import load_variables

        saved_cfg, variables = load_variables(init_from)
        a, b = C.to_dict(saved_cfg)["nets"], C.to_dict(self.cfg)["nets"]
        if _widens_view(a, b):
            variables = {**variables, "global_policy": add_view_channel(variables["global_policy"])}
            print(f"--init-from {init_from}: its Global Policy widened to the 5-channel view (zero weights on the "
                  "path-nearness channel: the same policy until trained)")
            return variables
        if a != b:
            diff = [f"nets.{k}" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
            raise C.ConfigError(
                f"--init-from {init_from}: its networks differ from this config's ({', '.join(diff)}); use the "
                f"--config / --set values it was trained with (its config.json)"
            )
        return variables

    def _pretrain_frames(self, params):
        """`aux.frames` views from random poses in the train scenes: rgb uint8[N, S, S, 3], seg int32[N, S, S] and
        the smoothed ground-truth ego maps float32[N, V, V, 2] (the mapper's targets)."""
        cfg = self.cfg
        n, b = cfg.aux.frames, cfg.num_envs
        keys = jax.random.split(jax.random.PRNGKey(cfg.seed + 1), -(-n // b))

        @jax.jit
        def views(p, k):  # the scenes as an argument, not as constants folded into the program
            s = jax.vmap(self.env.reset)(p, jax.random.split(k, b))
            ego = jax.vmap(lambda st: gt_ego_map(cfg.maps, st, cfg.env.robot.cam_forward, cfg.env.far, True))(s)
            return s.obs.rgb, s.obs.seg, ego

        out = [jax.device_get(views(params, k)) for k in keys]
        return tuple(jnp.asarray(np.concatenate([o[i] for o in out])[:n]) for i in range(3))

    def _local_warm_start(self, runner, rgb):
        """Imitation warm start of the Local Policy: the planner's direction, taught on random goals."""
        from tvenet_jax.training.imitation import warm_start_local

        cfg, t = self.cfg, time.time()
        run = jax.jit(
            functools.partial(
                warm_start_local, self.trainer.nets.local_policy, cfg=cfg.imitation,
                max_rho=2.0 * cfg.planner.step_m, max_t=cfg.episode_steps,
            )
        )
        local, losses, accs = run(runner.variables["local_policy"], rgb, jax.random.PRNGKey(cfg.seed + 4))
        losses, accs = np.asarray(losses), np.asarray(accs)
        if not np.isfinite(losses).all():
            raise NonFiniteError(
                f"local warm start: loss is not finite; nothing was saved: lower imitation.warmup_lr (now "
                f"{cfg.imitation.warmup_lr:g}) or skip it (--set imitation.warmup_steps=0)"
            )
        k = max(1, len(losses) // 10)
        print(
            f"local warm start: {cfg.imitation.warmup_steps} steps, loss {losses[:k].mean():.3f} -> "
            f"{losses[-k:].mean():.3f}, teacher agreement {accs[:k].mean():.3f} -> {accs[-k:].mean():.3f} "
            f"({time.time() - t:.0f} s)"
        )
        self.logger.write(0, {"imitation/warmup_loss_last": float(losses[-k:].mean()),
                              "imitation/warmup_acc_last": float(accs[-k:].mean())})
        return runner.replace(variables={**runner.variables, "local_policy": local})

    def _aux_stage(self, runner, rgb, seg):
        """Aux: pretrain the mapper's visual encoder on classification + segmentation of rendered frames."""
        from tvenet_jax.networks.aux import make_aux_model, transfer_encoder
        from tvenet_jax.training.mapper import train_aux

        cfg = self.cfg
        t = time.time()
        n = cfg.aux.frames
        aux_net = make_aux_model(cfg.nets.mapper, cfg.nets.aux)
        aux_vars = aux_net.init(jax.random.PRNGKey(cfg.seed + 2))
        aux_vars = transfer_encoder(runner.variables["mapper"], aux_vars)  # start from the mapper's encoder
        run = jax.jit(
            functools.partial(train_aux, aux_net, steps=cfg.aux.steps, batch_size=cfg.aux.batch_size, lr=cfg.aux.lr)
        )
        aux_vars, losses, accs = run(aux_vars, rgb, seg, jax.random.PRNGKey(cfg.seed + 3))
        losses, accs = np.asarray(losses), np.asarray(accs)
        if not np.isfinite(losses).all():
            i = int(np.argmin(np.isfinite(losses)))
            raise NonFiniteError(
                f"aux stage: loss is {losses[i]} at step {i + 1} of {cfg.aux.steps}; nothing was saved: lower aux.lr "
                f"(now {cfg.aux.lr:g}, e.g. --set aux.lr={cfg.aux.lr / 10:g}) or skip it (--set aux.enabled=false)"
            )
        k = max(1, len(losses) // 10)
        print(
            f"aux stage: {n} frames, {cfg.aux.steps} steps, loss {losses[:k].mean():.3f} -> {losses[-k:].mean():.3f},"
            f" seg acc {accs[:k].mean():.3f} -> {accs[-k:].mean():.3f} ({time.time() - t:.0f} s)"
        )
        self.logger.write(
            0,
            {
                "aux/loss_first": float(losses[:k].mean()),
                "aux/loss_last": float(losses[-k:].mean()),
                "aux/seg_acc_last": float(accs[-k:].mean()),
            },
        )
        mapper = transfer_encoder(aux_vars, runner.variables["mapper"])
        return runner.replace(variables={**runner.variables, "mapper": mapper})

    def _mapper_pretrain(self, runner, chunks: int = 10):
        """`mapper.pretrain_updates` mapper + pose updates on the replay (the seeded views) before any rollout."""
        cfg, n = self.cfg, self.cfg.mapper.pretrain_updates
        if not n:
            return runner
        t, tr = time.time(), self.trainer

        @jax.jit
        def run(r, key, updates):  # the update count is traced (train_mapper's loop): one program for every chunk
            v, o, stats = train_mapper(tr.nets, tr.opt_mapper, cfg.mapper, r.variables, r.opt_mapper, r.replay, key,
                                       updates)
            return r.replace(variables=v, opt_mapper=o), stats.bce

        bces = []
        for i in range(min(chunks, n)):
            size = n // chunks + (i < n % chunks)
            runner, bce = run(runner, jax.random.PRNGKey(cfg.seed + 5 + i), jnp.int32(size))
            bces.append(float(bce))
        if not np.isfinite(bces).all():
            raise NonFiniteError(
                f"mapper pretraining: loss is not finite; nothing was saved: lower mapper.lr (now {cfg.mapper.lr:g}) "
                f"or skip it (--set mapper.pretrain_updates=0)"
            )
        print(f"mapper pretraining: {n} updates on {int(runner.replay.size)} seeded views, BCE {bces[0]:.3f} -> "
              f"{bces[-1]:.3f} ({time.time() - t:.0f} s)")
        self.logger.write(0, {"mapper/pretrain_bce_first": bces[0], "mapper/pretrain_bce_last": bces[-1]})
        return runner

    def wait_for_epoch_compile(self) -> None:
        """Block until the epoch program `prepare(compile_ahead=True)` started compiling is ready."""
        job, self._epoch_compile = self._epoch_compile, None
        if job is None:
            return
        waited = job.wait()
        if job.error is None:
            print(f"epoch program compiled alongside the set-up ({job.seconds:.0f} s; waited {waited:.0f} s)")
        else:
            print(f"note: compiling the epoch ahead failed ({type(job.error).__name__}); the first epoch compiles it")

    def reset_fn(self, runner, params):
        """`Trainer.reset` through the program that started the first episodes."""
        key, k = jax.random.split(runner.key)
        return self.start_fn(runner.replace(key=key), params, k)

    # -- training -----------------------------------------------------------------------------------------
    def train(self, stop_after: int = 0, budget_s: float = 0.0) -> None:
        """Run the remaining epochs; stop early after `stop_after` epochs or once `budget_s` seconds of wall clock
        have passed (the epoch that crosses it is finished and checkpointed, so `--resume` continues there)."""
        from tqdm import tqdm

        t_start = time.time()
        self.wait_for_epoch_compile()
        start = int(self.runner.epoch)
        total = self.cfg.num_epochs
        bar = tqdm(range(start, total), initial=start, total=total, desc="epochs", dynamic_ncols=True)
        try:
            self._train_epochs(bar, t_start, stop_after, budget_s)
        finally:
            bar.close()
            self.ckpt.finish()  # the last checkpoint is on disk when train() returns

    def _train_epochs(self, bar, t_start: float, stop_after: int, budget_s: float) -> None:
        cfg = self.cfg
        epochs_per_episode = cfg.episode_steps // cfg.epoch_steps
        done, t_logged = 0, t_start
        for epoch in bar:
            params = self.params_for_epoch(epoch)
            if epoch % epochs_per_episode == 0 and epoch > 0:
                self.runner = self.reset_fn(self.runner, params)
            t = time.time()
            self.runner, metrics = self.epoch_fn(self.runner, params)
            metrics = jax.device_get(metrics)
            dt = time.time() - t
            flat = flatten_metrics(metrics)
            flat["perf/env_frames_per_s"] = cfg.epoch_steps * cfg.num_envs / dt
            flat["perf/epoch_s"] = dt
            # Wall clock since the previous epoch's row: adds what epoch_s leaves out (the wait for the previous
            # background checkpoint, curve drawing, episode resets; the first row also counts the set-up since train()).
            now = time.time()
            flat["perf/wall_s"], t_logged = now - t_logged, now
            flat["perf/wall_env_frames_per_s"] = cfg.epoch_steps * cfg.num_envs / flat["perf/wall_s"]
            step = (epoch + 1) * cfg.epoch_steps * cfg.num_envs
            self.logger.write(step, flat)
            bad = first_non_finite(flat)
            if bad is not None:
                bar.close()
                last = self.ckpt.latest()
                kept = f"the last good checkpoint is epoch {last} in {self.ckpt.dir}" if last else "none was saved"
                raise NonFiniteError(
                    f"epoch {epoch + 1} (env step {step}): {bad} = {flat[bad]}; training stopped without saving "
                    f"this epoch ({kept}); lower the learning rates (ppo_local.lr, ppo_global.lr, mapper.lr) or the "
                    "reward/noise scales, then continue with --resume"
                )
            bar.set_postfix(
                {
                    "fps": f"{flat['perf/env_frames_per_s']:.1f}",
                    "map": f"{flat['mapper/bce']:.3f}",
                    "gret": f"{flat['global_return']:.3f}",
                    "cov": f"{flat['coverage_m2']:.1f}",
                }
            )
            write_run_curves(self.workdir)
            over_budget = budget_s and time.time() - t_start >= budget_s
            if (epoch + 1) % cfg.checkpoint_every == 0 or epoch + 1 == cfg.num_epochs or over_budget:
                self.ckpt.save(epoch + 1, self.runner, cfg, background=True)
            done += 1
            if (stop_after and done >= stop_after) or over_budget:
                if over_budget:
                    print(f"\nwall-clock budget reached after epoch {epoch + 1}; continue with --resume")
                break

    # -- final evaluation ---------------------------------------------------------------------------------
    def evaluate_and_report(self) -> dict:
        from tvenet_jax.training.report import evaluate_and_report

        table = evaluate_and_report(self)
        print(f"learning curves: {write_run_curves(self.workdir)}")
        return table


def _widens_view(saved: dict, wanted: dict) -> bool:
    """The networks config dicts differ only in the Global Policy taking the 5-channel view (`in_channels` 4 -> 5,
    and the nearness channel's `distance_scale_m`), so `add_view_channel` can start from the saved weights."""
    a, b = saved["global_policy"], wanted["global_policy"]
    if (a["in_channels"], b["in_channels"]) != (4, 5):
        return False
    a = {**a, "in_channels": 5, "distance_scale_m": b["distance_scale_m"]}
    return {**saved, "global_policy": a} == wanted
