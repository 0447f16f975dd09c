"""Batched, chunked scoring of rows with a reliability model (bounded memory, few compiles)."""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from rtnav.reliability.guard import ReliabilityModel
from rtnav.reliability.learned import LearnedReliability

CHUNK = 16384


@partial(jax.jit, static_argnames="names")
def _score(model, x, names):
    return model.score(x, names)


_logits = jax.jit(lambda m, x: m.logits(x, m.schema.names))


@partial(jax.jit, static_argnames="names")
def _p_bad(model, x, names):
    return model.p_bad(x, names)


def _chunked(fn, x: np.ndarray, chunk: int) -> np.ndarray:
    """fn over row chunks, each padded (NaN rows) to a power of two <= chunk, so any N costs
    a handful of compiled shapes."""
    out = []
    for s in range(0, len(x), chunk):
        part = x[s : s + chunk]
        size = min(chunk, 1 << max(0, math.ceil(math.log2(len(part)))))
        padded = np.concatenate(
            [part, np.full((size - len(part), *part.shape[1:]), np.nan, part.dtype)]
        )
        out.append(np.asarray(fn(jnp.asarray(padded)))[: len(part)])
    return np.concatenate(out) if out else np.zeros((0, 3), np.float32)


def predict_reliability(
    model: ReliabilityModel, x: np.ndarray, names: tuple[str, ...], chunk: int = CHUNK
) -> np.ndarray:
    """Reliabilities [N, 3] of features x [N, F] named by names (any ReliabilityModel that is
    a pytree, e.g. LearnedReliability or HeuristicReliability)."""
    return _chunked(lambda c: _score(model, c, tuple(names)), x, chunk)


def predict_logits(model: LearnedReliability, x: np.ndarray, chunk: int = CHUNK) -> np.ndarray:
    """Uncalibrated logits [N, 3] of features x [N, F] in the model's schema order."""
    return _chunked(lambda c: _logits(model, c), x, chunk)


def predict_p_bad(
    model: LearnedReliability, x: np.ndarray, names: tuple[str, ...], chunk: int = CHUNK
) -> np.ndarray:
    """Calibrated P(bad) [N, 3] of features x [N, F] named by names (precise where P(bad) is
    tiny, unlike 1 - predict_reliability)."""
    return _chunked(lambda c: _p_bad(model, c, tuple(names)), x, chunk)


__all__ = ["predict_logits", "predict_p_bad", "predict_reliability"]
