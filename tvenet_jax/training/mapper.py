"""Supervised training of the Mapper (BCE on ego maps + pose-estimator regression), TMF, and the Aux stage."""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
import optax

from tvenet_jax.constants import NUM_SEMANTIC_CLASSES
from tvenet_jax.core.pose_rule import bounded_correction
from tvenet_jax.training.config import MapperTrainConfig, TMFConfig
from tvenet_jax.training.replay import MapperSample, Replay, sample


@flax.struct.dataclass
class MapperStats:
    loss: jnp.ndarray
    bce: jnp.ndarray
    pose: jnp.ndarray
    updates: jnp.ndarray


def bce_with_logits(logits, targets, occupied_pos_weight: float = 1.0):
    """Mean binary cross-entropy (paper IV.C.2) on logits [..., 2] (occupied, explored), numerically stable.

    `occupied_pos_weight` w scales the positive terms of occupied cells in both channels: "occupied" and
    "explored where occupied". Occupied cells are a few percent of an ego map; weighting only their occupied
    channel leaves the mapper calling walls unexplored (P(explored) 0.29 on occupied cells in the CPU default),
    and a cell counts as occupied only if it is also explored. 1.0 is plain BCE.
    """
    w = jnp.asarray(occupied_pos_weight, logits.dtype)
    occ = targets[..., :1]
    pos_w = jnp.concatenate([jnp.broadcast_to(w, occ.shape), 1.0 + (w - 1.0) * occ], axis=-1)
    nll = -(pos_w * targets * jax.nn.log_sigmoid(logits) + (1.0 - targets) * jax.nn.log_sigmoid(-logits))
    return jnp.mean(nll)


def mapper_loss(nets, variables, batch: MapperSample, key, pose_coef: float, occupied_pos_weight: float = 1.0):
    """Loss of the mapper (BCE vs ground-truth ego maps) plus the pose estimator (MSE vs the true correction).

    variables: {'mapper': ..., 'pose': ...}; returns (loss, (bce, pose_mse, new_batch_stats of the mapper)).
    The pose estimator trains on the pair of maps the agent gave it at rollout time (current prediction and the
    previous one warped by odometry, both from the same eval-mode mapper), so it learns what it will see.
    """
    rgb = batch.rgb.astype(jnp.float32) / 255.0
    out, mapper_updates = nets.mapper.apply(
        variables["mapper"], rgb, train=True, rngs={"dropout": jax.random.fold_in(key, 0)}
    )
    bce = bce_with_logits(out.logits, batch.ego_gt, occupied_pos_weight)
    pred, _ = nets.pose.apply(
        variables["pose"],
        batch.ego_pred.astype(jnp.float32),
        batch.prev_warped.astype(jnp.float32),
        train=True,
        rngs={"dropout": jax.random.fold_in(key, 1)},
    )
    pred = bounded_correction(pred)
    w = batch.pose_weight
    pose_mse = jnp.sum(w * jnp.mean((pred - batch.pose_target) ** 2, axis=-1)) / jnp.maximum(jnp.sum(w), 1.0)
    return bce + pose_coef * pose_mse, (bce, pose_mse, mapper_updates)


def make_mapper_optimizer(cfg: MapperTrainConfig) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr))


def _trainable(variables):
    return {"mapper": variables["mapper"]["params"], "pose": variables["pose"]["params"]}


def _merge(variables, params, mapper_updates):
    mapper = {**variables["mapper"], "params": params["mapper"], **mapper_updates}
    pose = {**variables["pose"], "params": params["pose"]}
    return {**variables, "mapper": mapper, "pose": pose}


def mapper_update_step(nets, optimizer, cfg: MapperTrainConfig, variables, opt_state, batch: MapperSample, key):
    def loss_fn(p):
        v = _merge(variables, p, {})
        return mapper_loss(nets, v, batch, key, cfg.pose_loss_coef, cfg.occupied_pos_weight)

    (loss, (bce, pose_mse, mapper_updates)), grads = jax.value_and_grad(loss_fn, has_aux=True)(_trainable(variables))
    updates, opt_state = optimizer.update(grads, opt_state, _trainable(variables))
    params = optax.apply_updates(_trainable(variables), updates)
    return _merge(variables, params, mapper_updates), opt_state, (loss, bce, pose_mse)


def tmf_updates(cfg: TMFConfig, loss_ema, loss0) -> jnp.ndarray:
    """Training Mapper First: many mapper updates per epoch while the mapper is poor, fewer as its loss falls."""
    if not cfg.enabled:
        return jnp.int32(cfg.fixed_updates)
    ratio = jnp.where(loss0 > 0, loss_ema / jnp.maximum(loss0, 1e-8), 1.0)
    n = cfg.start_updates * jnp.clip(ratio, 0.0, 1.0) ** cfg.power
    return jnp.clip(jnp.round(n), cfg.min_updates, cfg.start_updates).astype(jnp.int32)


def train_mapper(nets, optimizer, cfg: MapperTrainConfig, variables, opt_state, replay: Replay, key, num_updates):
    """`num_updates` (traced) minibatch updates from the replay. Returns (variables, opt_state, MapperStats)."""

    def body(i, carry):
        v, o, acc = carry
        k = jax.random.fold_in(key, i)
        batch = sample(replay, k, cfg.batch_size)
        v, o, (loss, bce, pose) = mapper_update_step(nets, optimizer, cfg, v, o, batch, jax.random.fold_in(k, 1))
        return v, o, acc + jnp.stack([loss, bce, pose])

    variables, opt_state, acc = jax.lax.fori_loop(0, num_updates, body, (variables, opt_state, jnp.zeros(3)))
    mean = acc / jnp.maximum(num_updates, 1)
    return variables, opt_state, MapperStats(loss=mean[0], bce=mean[1], pose=mean[2], updates=num_updates)


# ------------------------------------------------------------------------------------------- Aux stage


def aux_loss(aux_net, variables, rgb, seg, train: bool = True):
    """Multi-label class-presence BCE + per-pixel semantic segmentation cross-entropy (labels from the renderer)."""
    present = jax.nn.one_hot(seg, NUM_SEMANTIC_CLASSES).max(axis=(1, 2))
    res = aux_net.apply(variables, rgb.astype(jnp.float32) / 255.0, train=train)
    out, updates = res if train else (res, {})
    cls = jnp.mean(optax.sigmoid_binary_cross_entropy(out.cls_logits, present))
    segl = jnp.mean(optax.softmax_cross_entropy_with_integer_labels(out.seg_logits, seg))
    acc = jnp.mean(jnp.argmax(out.seg_logits, -1) == seg)
    return cls + segl, (cls, segl, acc, updates)


def train_aux(aux_net, variables, frames_rgb, frames_seg, key, steps: int, batch_size: int, lr: float):
    """Pretrain the visual encoder on rendered frames (uint8[N, S, S, 3], int32[N, S, S]). Returns
    (variables, per-step losses float32[steps], seg accuracy at the end)."""
    opt = optax.adam(lr)
    params = variables["params"]
    opt_state = opt.init(params)

    def step(carry, k):
        v, o = carry
        idx = jax.random.randint(k, (batch_size,), 0, frames_rgb.shape[0])

        def loss_fn(p):
            return aux_loss(aux_net, {**v, "params": p}, frames_rgb[idx], frames_seg[idx])

        (loss, (_, _, acc, updates)), grads = jax.value_and_grad(loss_fn, has_aux=True)(v["params"])
        upd, o = opt.update(grads, o, v["params"])
        v = {**v, **updates, "params": optax.apply_updates(v["params"], upd)}
        return (v, o), (loss, acc)

    (variables, _), (losses, accs) = jax.lax.scan(step, (variables, opt_state), jax.random.split(key, steps))
    return variables, losses, accs
