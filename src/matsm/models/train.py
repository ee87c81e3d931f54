"""Training a run (``matsm.models.run``): one jitted function per epoch.

Every random choice is a function of the seed and the epoch (the shuffle and the
reparameterization noise of epoch e use ``seed`` and ``e`` only), so a run killed at any
moment and resumed from its last checkpoint ends with exactly the parameters of an
uninterrupted run.
"""

from __future__ import annotations

import math
import time
from functools import partial

import jax
import jax.numpy as jnp
import optax

from matsm.data import Segments
from matsm.data.segments import gather
from matsm.folder import Loop, TrainError, all_finite, training
from matsm.models.config import RunConfig, TrainConfig
from matsm.models.kinds import build
from matsm.models.run import Run, preflight, split_episodes
from matsm.progress import progress_bar


def make_epoch(model, optimizer, segments: Segments):
    """A jitted epoch: (params, opt_state, steps, windows, idx [n, B], key) -> (params, opt_state,
    mean loss terms). One ``lax.scan`` over the batches; each gathers its windows by index.

    Args:
        model: the model kind (its ``loss``).
        optimizer: the optax optimizer.
        segments: the training windows (their horizon, offset and joint are baked in).

    Returns:
        The epoch function; its terms also hold "parameters": 0 if the parameters are finite, else NaN.
    """
    horizon, offset, joint = segments.horizon, segments.offset, segments.joint

    @jax.jit
    def epoch(params, opt_state, steps, windows, idx, key):
        def update(carry, xs):
            params, opt_state = carry
            rows, k = xs
            past, future = gather(steps, windows[rows], horizon, offset, joint)
            (_, terms), grads = jax.value_and_grad(model.loss, has_aux=True)(params, past, future, k)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), terms

        keys = jax.random.split(key, idx.shape[0])
        (params, opt_state), terms = jax.lax.scan(update, (params, opt_state), (idx, keys))
        finite = all_finite(params)
        return params, opt_state, jax.tree.map(jnp.mean, terms) | {"parameters": jnp.where(finite, 0.0, jnp.nan)}

    return epoch


@partial(jax.jit, static_argnums=(0, 4, 5, 6))
def evaluate(model, params, steps, windows, horizon, offset, joint, key):
    """Loss terms on the given windows (one batch).

    Args:
        model: the model kind (its ``loss``); static.
        params: its parameters.
        steps: the dataset's steps [S, A, C] (``Segments.steps``).
        windows: the windows' rows [B, 3] of ``Segments.windows``.
        horizon: H; static.
        offset: the indices of the position features; static.
        joint: whether the windows are joint; static.
        key: the PRNG key of the loss's noise.

    Returns:
        The loss terms by name, batch means.
    """
    past, future = gather(steps, windows, horizon, offset, joint)
    return model.loss(params, past, future, key)[1]


def windows(model, data, t: TrainConfig) -> tuple[Segments, Segments | None]:
    """The training windows and the held-out ones (None without validation).

    Args:
        model: the model kind (its ``horizon`` and ``joint_windows``).
        data: the dataset.
        t: the training config (``validation``, ``seed``, ``batch_size``).

    Returns:
        (training segments, held-out segments or None).
    """
    train_eps, val_eps = split_episodes(data.episodes, t.validation, t.seed)
    train_seg = Segments(data, model.horizon, joint=model.joint_windows, episodes=train_eps)
    val_seg = Segments(data, model.horizon, joint=model.joint_windows, episodes=val_eps) if len(val_eps) else None
    if len(train_seg) < t.batch_size:
        raise TrainError(f"batch size {t.batch_size} exceeds the {len(train_seg)} training windows")
    return train_seg, val_seg


def not_finite(record: dict, finite) -> list[str]:
    """What of an epoch's record (and its parameters) is not finite: the NaN guard.

    Args:
        record: the epoch's metrics by name (its "epoch" is skipped).
        finite: the epoch's "parameters" term: 0 if the parameters are finite, else NaN.

    Returns:
        The names of the values that are not finite, "the parameters" among them.
    """
    bad = [k for k, v in record.items() if k != "epoch" and not math.isfinite(v)]
    return bad + ([] if math.isfinite(float(finite)) else ["the parameters"])


def train(cfg: RunConfig, resume: bool = False, progress: bool = True, stop_after: int | None = None):
    """Train (or resume) the run.

    Args:
        cfg: the run config.
        resume: go on from the run folder's last checkpoint.
        progress: whether to show progress bars.
        stop_after: end the call after that many epochs of this call (for tests of resuming), or None.

    Returns:
        (model, params).
    """
    preflight(cfg)
    return training(Run, cfg, resume, lambda run: fit(run, resume, progress, stop_after))


def fit(run: Run, resume: bool, progress: bool, stop_after: int | None):
    """``train``'s work, in the folder it holds.

    Args:
        run: the run folder.
        resume: go on from its last checkpoint.
        progress: whether to show progress bars.
        stop_after: end after that many epochs of this call, or None.

    Returns:
        (model, params).
    """
    cfg = run.cfg
    t = cfg.train
    data = run.data(progress)
    model = build(cfg, data.spec)
    train_seg, val_seg = windows(model, data, t)

    optimizer = optax.adam(t.learning_rate)
    past, future = train_seg.batch(jnp.arange(2))
    params = model.init(jax.random.PRNGKey(t.seed), past, future)
    loop = Loop(run, resume, "epoch", t.checkpoint_every, t.epochs)
    state = loop.restored({"params": params, "opt_state": optimizer.init(params)})
    epoch_fn = make_epoch(model, optimizer, train_seg)
    if val_seg is not None:
        val_windows = val_seg.windows[val_seg.order(t.seed)[: t.validation_windows]]
    end = t.epochs if stop_after is None else min(t.epochs, loop.start + stop_after)
    with loop, progress_bar(f"training {cfg.model}", total=t.epochs, unit="epochs", enabled=progress) as bar:
        bar.advance(loop.start)
        for epoch in range(loop.start + 1, end + 1):
            began = time.perf_counter()
            idx = train_seg.epoch(t.batch_size, seed=t.seed * 1_000_003 + epoch)
            idx = idx[:t.batches] if t.batches else idx
            key = jax.random.fold_in(jax.random.PRNGKey(t.seed), epoch)
            params, opt_state, terms = epoch_fn(state["params"], state["opt_state"], train_seg.steps,
                                                train_seg.windows, idx, key)
            finite = terms.pop("parameters")
            record = {"epoch": epoch, **{f"train/{k}": float(v) for k, v in terms.items()}}
            if val_seg is not None:
                val = evaluate(model, params, val_seg.steps, val_windows, model.horizon, val_seg.offset,
                               val_seg.joint, jax.random.PRNGKey(t.seed + 1))
                record |= {f"val/{k}": float(v) for k, v in val.items()}
            loop.guard(epoch, not_finite(record, finite))
            state = {"params": params, "opt_state": opt_state}
            record["seconds"] = round(time.perf_counter() - began, 3)
            loop.metrics.write(record)
            loop.checkpoint(epoch, state)
            bar.advance(1, **{k.split("/")[-1] if k.startswith("train") else k: v
                              for k, v in record.items() if k.startswith(("train/", "val/"))})
    return model, state["params"]
