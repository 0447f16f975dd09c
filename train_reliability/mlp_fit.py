"""Fit the reliability MLP ensemble (rtnav.reliability.learned.ReliabilityMLP) with optax.

Targets: the three labels (pose, bearing, distance) plus auxiliary ones (the error beyond
other tolerances, `labels.training_targets`). Loss: episode-weighted binary cross-entropy,
averaged over the targets. Each member of the ensemble is fitted on its own seed and its own
validation split grouped by scene (members differ in initialisation, minibatch order and the
scenes that stop them); one jitted call per epoch runs a `lax.scan` over shuffled minibatches
(the rows are padded to whole batches with zero-weight rows, so folds of similar size share
one compiled epoch, and the compiled steps are cached across fits of the same shape); after
each epoch the weighted loss of the three labels on the validation split decides early
stopping, and the best epoch's parameters are kept. Deterministic given the seed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from functools import lru_cache

import jax
import jax.numpy as jnp
import numpy as np
import optax

from rtnav.reliability.learned import Normaliser, ReliabilityMLP, normalise
from rtnav.train_reliability.split import group_holdout


@dataclass(frozen=True)
class MLPConfig:
    """MLP shape and optimisation."""

    # Shape and decay chosen on synthetic rows of 341 mostly uninformative columns (smaller
    # and more decayed beat 128-64 there by ~0.01 AUROC). On simulated-log rows, three members
    # and the auxiliary targets each bought ~0.01 held-out AUROC over one MLP of the labels;
    # batch 512 (vs 2048) trains small row sets for more steps at no loss.
    hidden: tuple[int, ...] = (64, 32)
    learning_rate: float = 1e-3  # AdamW
    weight_decay: float = 0.05  # decoupled (AdamW), per unit learning rate
    batch_size: int = 512
    max_epochs: int = 200
    patience: int = 6  # epochs without a better validation loss before stopping
    val_fraction: float = 0.15  # rows (whole scenes) held out for early stopping
    clip: float = 8.0  # bound on standardised inputs
    members: int = 3  # MLPs averaged (in logit space)
    aux_bearing_deg: tuple[float, ...] = (10.0, 20.0, 45.0, 60.0, 90.0)
    aux_distance_m: tuple[float, ...] = (0.25, 1.0, 2.0, 4.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        for name in ("aux_bearing_deg", "aux_distance_m"):
            object.__setattr__(self, name, tuple(float(t) for t in getattr(self, name)))
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden widths must be positive, got {self.hidden}")
        if self.batch_size < 1 or self.max_epochs < 1 or self.patience < 1 or self.members < 1:
            raise ValueError("batch_size, max_epochs, patience and members must be >= 1")
        if min(self.aux_bearing_deg + self.aux_distance_m, default=1.0) <= 0:
            raise ValueError("auxiliary tolerances must be > 0")
        if self.learning_rate <= 0 or self.weight_decay < 0 or self.clip <= 0:
            raise ValueError("learning_rate and clip must be > 0, weight_decay >= 0")

    @property
    def outputs(self) -> int:
        """Logits per member: the three heads, then the auxiliary targets."""
        return 3 + len(self.aux_bearing_deg) + len(self.aux_distance_m)

    def to_dict(self) -> dict:
        return asdict(self)


def fit_normaliser(x: np.ndarray, clip: float) -> Normaliser:
    """Mean and standard deviation of every column over its finite values; columns with any
    NaN get a missing indicator. A constant or all-missing column gets scale 1 (mean 0)."""
    x = np.asarray(x, np.float64)
    finite = np.isfinite(x)
    count = np.maximum(finite.sum(axis=0), 1)
    mean = np.where(finite, x, 0.0).sum(axis=0) / count
    std = np.sqrt((np.where(finite, x - mean, 0.0) ** 2).sum(axis=0) / count)
    scale = np.where(std > 1e-6, std, 1.0)
    return Normaliser(
        mean=jnp.asarray(mean, jnp.float32),
        scale=jnp.asarray(scale, jnp.float32),
        missing=jnp.asarray(np.flatnonzero(np.isnan(x).any(axis=0)), jnp.int32),
        clip=float(clip),
    )


def _bce(logits: jax.Array, y: jax.Array, w: jax.Array) -> jax.Array:
    """Weighted mean over rows of the per-head mean binary cross-entropy."""
    per_row = optax.sigmoid_binary_cross_entropy(logits, y).mean(axis=-1)
    return jnp.sum(w * per_row) / jnp.maximum(jnp.sum(w), 1e-12)


def _optimiser(config: MLPConfig) -> optax.GradientTransformation:
    return optax.adamw(config.learning_rate, weight_decay=config.weight_decay)


@lru_cache(maxsize=8)
def _make_steps(config: MLPConfig, batch: int):
    """Jitted (epoch, val_loss) for this config and batch size, shared by every fit."""
    model = ReliabilityMLP(config.hidden, config.outputs)
    tx = _optimiser(config)

    def loss_fn(params, x, y, w):
        return _bce(model.apply({"params": params}, x), y, w)

    def label_loss(params, x, y, w):
        return _bce(model.apply({"params": params}, x)[:, :3], y[:, :3], w)

    @jax.jit
    def epoch(params, opt_state, key, x, y, w):
        # x: [nb x batch, D], padded rows have w = 0.
        idx = jax.random.permutation(key, x.shape[0]).reshape(-1, batch)

        def body(carry, i):
            params, opt_state = carry
            loss, grads = jax.value_and_grad(loss_fn)(params, x[i], y[i], w[i])
            updates, opt_state = tx.update(grads, opt_state, params)
            return (optax.apply_updates(params, updates), opt_state), loss

        (params, opt_state), losses = jax.lax.scan(body, (params, opt_state), idx)
        return params, opt_state, losses.mean()

    return epoch, jax.jit(label_loss)


_normalise = jax.jit(normalise)


@lru_cache(maxsize=8)
def _init(hidden: tuple[int, ...], outputs: int):
    return jax.jit(ReliabilityMLP(hidden, outputs).init)


def _padded(z, y, w, multiple: int):
    """Normalised inputs, targets and weights on the device, padded with zero-weight rows to
    a multiple of `multiple` (NumPy padding: no per-shape compiles)."""
    pad = (-len(z)) % multiple
    arrays = (z, np.asarray(y, np.float32), np.asarray(w, np.float32))
    return tuple(
        jnp.asarray(np.concatenate([a, np.zeros((pad, *a.shape[1:]), np.float32)])) for a in arrays
    )


@dataclass
class FittedMLP:
    """params: flax tree of the members stacked on a leading axis; normaliser; history: per
    member, per-epoch train/val loss and best epoch."""

    params: dict
    normaliser: Normaliser
    history: dict


def fit_mlp(
    x: np.ndarray,
    targets: np.ndarray,
    weights: np.ndarray,
    groups: np.ndarray,
    config: MLPConfig,
    seed: int,
    progress: Callable[[str], None] | None = None,
) -> FittedMLP:
    """x [N, F] features (NaN = missing); targets [N, config.outputs] 0/1 (the labels first,
    `labels.training_targets`); weights [N]; groups [N] scenes (early-stopping splits hold
    out whole groups). The normaliser is fitted on all of x, shared by the members."""
    targets = np.asarray(targets, np.float32)
    if targets.shape != (len(x), config.outputs):
        raise ValueError(
            f"targets must be [N, {config.outputs}] (3 labels + auxiliary), got {targets.shape}"
        )
    norm = fit_normaliser(x, config.clip)
    z = np.asarray(_normalise(norm, x))
    members = [
        _fit_member(z, targets, weights, groups, config, seed * 7919 + m, progress)
        for m in range(config.members)
    ]
    params = jax.tree.map(lambda *leaves: np.stack(leaves), *[p for p, _ in members])
    history = {
        "members": [h for _, h in members],
        "best_epoch": [h["best_epoch"] for _, h in members],
        "epochs_run": [h["epochs_run"] for _, h in members],
        "best_val_loss": float(np.mean([h["best_val_loss"] for _, h in members])),
    }
    return FittedMLP(params=params, normaliser=norm, history=history)


def _fit_member(z, targets, weights, groups, config, seed, progress):
    val = group_holdout(groups, config.val_fraction, seed)
    train = ~val
    n_train = int(train.sum())
    batch = min(config.batch_size, 1 << math.ceil(math.log2(n_train)))  # small sets: one batch
    zt, yt, wt = _padded(z[train], targets[train], weights[train], batch)
    zv, yv, wv = _padded(z[val], targets[val], weights[val], 1024)
    key_init, key_epochs = jax.random.split(jax.random.key(seed))
    params = _init(config.hidden, config.outputs)(key_init, zt[:1])["params"]
    opt_state = _optimiser(config).init(params)
    epoch, val_loss = _make_steps(config, batch)

    best, best_loss, best_epoch = params, float("inf"), -1
    history = {"train_loss": [], "val_loss": []}
    for e in range(config.max_epochs):
        params, opt_state, tl = epoch(
            params, opt_state, jax.random.fold_in(key_epochs, e), zt, yt, wt
        )
        vl = float(val_loss(params, zv, yv, wv))
        history["train_loss"].append(float(tl))
        history["val_loss"].append(vl)
        if vl < best_loss:
            best, best_loss, best_epoch = params, vl, e
        elif e - best_epoch >= config.patience:
            break
        if progress is not None:
            progress(f"  epoch {e + 1}: train {float(tl):.4f} val {vl:.4f}")
    history.update(
        best_epoch=best_epoch,
        best_val_loss=best_loss,
        epochs_run=len(history["val_loss"]),
        rows_train=n_train,
        rows_val=int(val.sum()),
    )
    return jax.tree.map(np.asarray, best), history


__all__ = ["FittedMLP", "MLPConfig", "fit_mlp", "fit_normaliser"]
