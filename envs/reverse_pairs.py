"""The paper's reverse-pair construction: which one-way episodes walk another's route backwards.

A candidate episode c is a reverse neighbour of a source episode s when c's reference path
follows s's path reversed. Matching is ordered and greedy: walk c's waypoints in order; for
each, take the nearest target point at or after a cursor; if it is within `tolerance` metres,
count the waypoint as matched and advance the cursor past that target point, so each target
point matches at most one waypoint and matches keep their order. The target is s's reversed
path, with or without its last point (s's start), whichever matches better. Accept when

    matched >= max(min_matched, min(len(c), len(target)) - 1)  and
    coverage = matched / max(len(c), len(target)) >= min_coverage.

Dividing by the longer length is our reading of the paper's "coverage": with one-to-one
matches it asks that nearly all of the shorter path be matched and that the two paths have
similar waypoint counts, which rejects a candidate that walks only part of the route. The
offsets between c's start and s's goal, and c's goal and s's start, are what a round trip on
the pair inherits (paper: start offset mean 1.77 m, max 5.52 m).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rtnav.envs.episodes import Episode


@dataclass(frozen=True)
class ReversePairConfig:
    """Paper defaults of reverse-pair matching."""

    tolerance: float = 2.0  # metres, largest waypoint-to-target distance that matches
    min_coverage: float = 0.8  # matched / longer path length
    min_matched: int = 2  # absolute floor on matched waypoints
    chunk_pairs: int = 65536  # candidate/source pairs matched per vectorised block


@dataclass(frozen=True)
class ReversePairs:
    """Accepted pairs, one row per source episode that found a reverse neighbour.

    source, partner: [M] int64 indices into the pool; matched: [M] int64 waypoints matched;
    coverage: [M] float64; start_offset: [M] metres from partner's start to source's goal;
    goal_offset: [M] metres from partner's goal to source's start.
    """

    source: np.ndarray
    partner: np.ndarray
    matched: np.ndarray
    coverage: np.ndarray
    start_offset: np.ndarray
    goal_offset: np.ndarray

    def __len__(self) -> int:
        return int(self.source.shape[0])

    def summary(self) -> dict[str, float]:
        """Pair count and endpoint offsets (mean / max, metres); NaN offsets when empty."""

        def stat(f, a: np.ndarray) -> float:
            return float(f(a)) if a.size else float("nan")

        return {
            "pairs": float(len(self)),
            "start_offset_mean": stat(np.mean, self.start_offset),
            "start_offset_max": stat(np.max, self.start_offset),
            "goal_offset_mean": stat(np.mean, self.goal_offset),
            "goal_offset_max": stat(np.max, self.goal_offset),
        }


def _pad(paths: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Variable-length paths -> ([N, L, 2] float64 padded with NaN, [N] lengths)."""
    lengths = np.array([len(p) for p in paths], dtype=np.int64)
    out = np.full((len(paths), int(lengths.max(initial=1)), 2), np.nan)
    for k, p in enumerate(paths):
        out[k, : len(p)] = p
    return out, lengths


def greedy_match(
    cand: np.ndarray, cand_len: np.ndarray, target: np.ndarray, target_len: np.ndarray, tol: float
) -> np.ndarray:
    """Ordered greedy matches of P candidate paths against P target paths.

    cand: [P, Lc, 2], target: [P, Lt, 2] metres, padded; *_len: [P] true lengths.
    Returns matched: [P] int64 candidate waypoints within tol of their target point (each
    target point matched at most once, in order).
    """
    p, lc = cand.shape[:2]
    lt = target.shape[1]
    cursor = np.zeros(p, dtype=np.int64)
    matched = np.zeros(p, dtype=np.int64)
    cols = np.arange(lt)[None, :]
    valid_t = cols < target_len[:, None]
    for k in range(lc):
        d = np.linalg.norm(target - cand[:, k : k + 1, :], axis=2)  # [P, Lt]
        d = np.where(valid_t & (cols >= cursor[:, None]), d, np.inf)
        j = np.argmin(d, axis=1)
        hit = (d[np.arange(p), j] <= tol) & (k < cand_len)
        matched += hit
        cursor = np.where(hit, j + 1, cursor)
    return matched


def match_scores(
    cand_paths: Sequence[np.ndarray],
    source_paths: Sequence[np.ndarray],
    config: ReversePairConfig = ReversePairConfig(),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Reverse matching of every candidate against every source.

    Returns (matched [C, S] int64, coverage [C, S] float64, accepted [C, S] bool), taking for
    each pair the better of the two targets (reversed source, reversed source minus its last
    point).
    """
    cand, cl = _pad([np.asarray(p, dtype=np.float64) for p in cand_paths])
    src, sl = _pad([np.asarray(p, dtype=np.float64) for p in source_paths])
    nc, ns = len(cl), len(sl)
    # Reverse each padded source within its own length: target[t] = source[len - 1 - t].
    t_idx = sl[:, None] - 1 - np.arange(src.shape[1])[None, :]
    rev = np.take_along_axis(src, np.clip(t_idx, 0, None)[..., None], axis=1)
    rev[t_idx < 0] = np.nan

    best_m = np.zeros((nc, ns), dtype=np.int64)
    best_cov = np.zeros((nc, ns))
    best_ok = np.zeros((nc, ns), dtype=bool)
    ci, si = np.meshgrid(np.arange(nc), np.arange(ns), indexing="ij")
    ci, si = ci.ravel(), si.ravel()
    for lo in range(0, ci.size, max(1, config.chunk_pairs)):
        c, s = ci[lo : lo + config.chunk_pairs], si[lo : lo + config.chunk_pairs]
        for drop in (0, 1):  # full reversed source, then without its last point
            tl = np.maximum(sl[s] - drop, 1)
            m = greedy_match(cand[c], cl[c], rev[s], tl, config.tolerance)
            cov = m / np.maximum(cl[c], tl)
            ok = (m >= np.maximum(config.min_matched, np.minimum(cl[c], tl) - 1)) & (
                cov >= config.min_coverage
            )
            better = (ok & ~best_ok[c, s]) | ((ok == best_ok[c, s]) & (cov > best_cov[c, s]))
            best_m[c, s] = np.where(better, m, best_m[c, s])
            best_cov[c, s] = np.where(better, cov, best_cov[c, s])
            best_ok[c, s] = np.where(better, ok, best_ok[c, s])
    return best_m, best_cov, best_ok


def find_reverse_pairs(
    episodes: Sequence[Episode], config: ReversePairConfig = ReversePairConfig()
) -> ReversePairs:
    """For every episode of the pool, its best reverse neighbour in the same scene, if any.

    Best = accepted with the highest coverage, then the smallest summed endpoint offset, then
    the lowest index. An episode is never its own neighbour.
    """
    rows: list[tuple[int, int, int, float, float, float]] = []
    groups: dict[str, list[int]] = {}
    for k, ep in enumerate(episodes):
        groups.setdefault(ep.scene_id, []).append(k)
    for members in groups.values():
        idx = np.array(members, dtype=np.int64)
        paths = [episodes[k].path for k in members]
        m, cov, ok = match_scores(paths, paths, config)  # [cand, source]
        np.fill_diagonal(ok, False)
        starts = np.array([episodes[k].path[0] for k in members], dtype=np.float64)
        goals = np.array([episodes[k].path[-1] for k in members], dtype=np.float64)
        start_off = np.linalg.norm(starts[:, None, :] - goals[None, :, :], axis=2)  # [c, s]
        goal_off = np.linalg.norm(goals[:, None, :] - starts[None, :, :], axis=2)
        for s in range(len(members)):
            cands = np.flatnonzero(ok[:, s])
            if not cands.size:
                continue
            order = np.lexsort((cands, start_off[cands, s] + goal_off[cands, s], -cov[cands, s]))
            c = int(cands[order[0]])
            rows.append(
                (
                    int(idx[s]),
                    int(idx[c]),
                    int(m[c, s]),
                    float(cov[c, s]),
                    float(start_off[c, s]),
                    float(goal_off[c, s]),
                )
            )
    rows.sort()
    cols = list(zip(*rows, strict=True)) if rows else [()] * 6
    return ReversePairs(
        source=np.array(cols[0], dtype=np.int64),
        partner=np.array(cols[1], dtype=np.int64),
        matched=np.array(cols[2], dtype=np.int64),
        coverage=np.array(cols[3], dtype=np.float64),
        start_offset=np.array(cols[4], dtype=np.float64),
        goal_offset=np.array(cols[5], dtype=np.float64),
    )
