"""Evaluation metrics on the host (NumPy): per-leg VLN metrics, Return conditional on Outbound,
exact McNemar tests on paired outcomes, and reason-code tables.

Rates are fractions in [0, 1]. A leg succeeds with a valid STOP within the success radius (3.0 m;
Return: of the Outbound start s0); it arrives when its final position is within the radius,
however it ended; the termination deficit is AR - SR.

Infrastructure failures (rows that ended because no policy server answered, the episode
table's `infrastructure_failure`) have no navigation outcome: the functions taking an
`infrastructure_failure` mask leave those rows out of every rate and report how many they
left out (`n_infrastructure`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import binomtest

from rtnav.protocol import END_STOP, ProtocolConfig
from rtnav.reason_codes import codes_of, name_of

SUCCESS_RADIUS = ProtocolConfig().success_radius  # m, both legs (docs/method.md, "Protocol")
NDTW_THRESHOLD = 3.0  # m, the standard VLN nDTW normaliser


def _vector(name: str, x, dtype=None) -> np.ndarray:
    a = np.asarray(x) if dtype is None else np.asarray(x, dtype)
    if a.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got shape {a.shape}")
    return a


def _same_length(**arrays: np.ndarray) -> int:
    lengths = {k: v.shape[0] for k, v in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"arrays differ in length: {lengths}")
    return next(iter(lengths.values()))


def _bool(name: str, x) -> np.ndarray:
    a = _vector(name, x)
    if a.dtype != bool and not np.isin(a, [0, 1]).all():
        raise ValueError(f"{name} must be boolean (0/1), got values {np.unique(a)[:5]}")
    return a.astype(bool)


def _check_radius(radius: float) -> None:
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius}")


def _mean(x: np.ndarray) -> float:
    return float(np.mean(x)) if x.size else float("nan")


def navigation_rows(infrastructure_failure, n: int) -> np.ndarray:
    """[N] bool: the rows with a navigation outcome (all of them when the mask is None)."""
    if infrastructure_failure is None:
        return np.ones((n,), bool)
    f = _bool("infrastructure_failure", infrastructure_failure)
    if f.shape[0] != n:
        raise ValueError(f"infrastructure_failure has {f.shape[0]} rows, the other arrays {n}")
    return ~f


# ----------------------------------------------------------------------------- per leg


def leg_success(final_distance, stopped, radius: float = SUCCESS_RADIUS) -> np.ndarray:
    """Valid STOP within `radius` m. final_distance [N] m, stopped [N] bool -> [N] bool."""
    _check_radius(radius)
    d = _vector("final_distance", final_distance, np.float64)
    s = _bool("stopped", stopped)
    _same_length(final_distance=d, stopped=s)
    return s & (d <= radius)


def leg_arrival(final_distance, radius: float = SUCCESS_RADIUS) -> np.ndarray:
    """Final position within `radius` m, whatever the STOP. [N] m -> [N] bool."""
    _check_radius(radius)
    return _vector("final_distance", final_distance, np.float64) <= radius


def spl(success, shortest_length, path_length) -> float:
    """Success weighted by path length: mean(S * l / max(p, l)). All [N]; lengths in m."""
    s = _bool("success", success)
    l_ = _vector("shortest_length", shortest_length, np.float64)
    p = _vector("path_length", path_length, np.float64)
    _same_length(success=s, shortest_length=l_, path_length=p)
    if (l_ < 0).any() or (p < 0).any():
        raise ValueError("path lengths must be >= 0")
    denom = np.maximum(p, l_)
    ratio = np.where(denom > 0, l_ / np.where(denom > 0, denom, 1.0), 1.0)
    return _mean(s * ratio)


def dtw(path, reference) -> float:
    """Dynamic time warping distance (Euclidean point cost) between [T, 2] and [R, 2] m."""
    q = np.asarray(path, np.float64)
    r = np.asarray(reference, np.float64)
    for name, a in (("path", q), ("reference", r)):
        if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] < 2:
            raise ValueError(f"{name} must be [T>=1, 2+], got shape {a.shape}")
    cost = np.linalg.norm(r[:, None, :2] - q[None, :, :2], axis=-1)  # [R, T]
    n, m = cost.shape
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    # Cells on one anti-diagonal depend only on the two previous ones: vectorise along it.
    for k in range(2, n + m + 1):
        i = np.arange(max(1, k - m), min(n, k - 1) + 1)
        j = k - i
        prev = np.minimum(np.minimum(acc[i - 1, j], acc[i, j - 1]), acc[i - 1, j - 1])
        acc[i, j] = cost[i - 1, j - 1] + prev
    return float(acc[n, m])


def ndtw(path, reference, threshold: float = NDTW_THRESHOLD) -> float:
    """Normalised DTW, exp(-DTW(path, reference) / (|reference| * threshold)), in (0, 1]."""
    _check_radius(threshold)
    r = np.asarray(reference)
    return float(np.exp(-dtw(path, reference) / (r.shape[0] * threshold)))


@dataclass(frozen=True)
class LegMetrics:
    """Metrics of one leg over N episodes; rates are fractions, distances m."""

    n: int
    sr: float  # success rate
    ar: float  # arrival rate
    deficit: float  # termination deficit, AR - SR
    spl: float
    ne: float  # mean navigation error (final distance), m
    osr: float  # oracle success rate: came within the radius at some point
    ndtw: float  # mean nDTW (nan when not given)
    n_infrastructure: int = 0  # rows left out as infrastructure failures (not in n)


def leg_metrics(
    final_distance,
    stopped,
    path_length,
    shortest_length,
    min_distance,
    ndtw_values=None,
    radius: float = SUCCESS_RADIUS,
    infrastructure_failure=None,
) -> LegMetrics:
    """Per-leg SR, AR, deficit, SPL, NE, OSR, nDTW. All inputs [N] (m, bool); min_distance is
    the smallest distance to the goal along each trajectory; ndtw_values [N] or None;
    infrastructure_failure [N] bool or None: rows left out of every metric."""
    if infrastructure_failure is not None:
        named = {
            "final_distance": final_distance,
            "stopped": stopped,
            "path_length": path_length,
            "shortest_length": shortest_length,
            "min_distance": min_distance,
        }
        if ndtw_values is not None:
            named["ndtw_values"] = ndtw_values
        named = {k: _vector(k, v) for k, v in named.items()}
        keep = navigation_rows(infrastructure_failure, _same_length(**named))
        kept = {k: v[keep] for k, v in named.items()}
        m = leg_metrics(**kept, radius=radius)
        return replace(m, n_infrastructure=int((~keep).sum()))
    success = leg_success(final_distance, stopped, radius)
    arrival = leg_arrival(final_distance, radius)
    d = _vector("final_distance", final_distance, np.float64)
    md = _vector("min_distance", min_distance, np.float64)
    _same_length(final_distance=d, min_distance=md)
    nd = (
        np.full(d.shape, np.nan)
        if ndtw_values is None
        else _vector("ndtw_values", ndtw_values, np.float64)
    )
    _same_length(final_distance=d, ndtw_values=nd)
    sr, ar = _mean(success), _mean(arrival)
    return LegMetrics(
        n=int(d.shape[0]),
        sr=sr,
        ar=ar,
        deficit=ar - sr,
        spl=spl(success, shortest_length, path_length),
        ne=_mean(d),
        osr=_mean(md <= radius),
        ndtw=_mean(nd),
    )


# ----------------------------------------------------------------------------- conditional


@dataclass(frozen=True)
class ReturnGivenOutbound:
    """Return metrics over the episodes whose Outbound succeeded."""

    n_outbound: int  # episodes with Outbound success (the denominator)
    n_success: int
    n_arrival: int
    sr: float  # SR_ret|out
    ar: float  # AR_ret|out
    deficit: float  # AR_ret|out - SR_ret|out
    n_infrastructure: int = 0  # episodes left out as infrastructure failures


def return_given_outbound(
    outbound_success, return_success, return_arrival, infrastructure_failure=None
) -> ReturnGivenOutbound:
    """SR_ret|out and AR_ret|out. All [N] bool (Return entries of failed Outbounds ignored);
    infrastructure_failure [N] bool or None: episodes left out (either leg failed so)."""
    out = _bool("outbound_success", outbound_success)
    ret = _bool("return_success", return_success)
    arr = _bool("return_arrival", return_arrival)
    _same_length(outbound_success=out, return_success=ret, return_arrival=arr)
    keep = navigation_rows(infrastructure_failure, out.shape[0])
    if (ret & ~arr & keep).any():
        raise ValueError("a Return success must also be an arrival")
    out = out & keep
    n = int(out.sum())
    ns, na = int((ret & out).sum()), int((arr & out).sum())
    sr = ns / n if n else float("nan")
    ar = na / n if n else float("nan")
    return ReturnGivenOutbound(n, ns, na, sr, ar, ar - sr, int((~keep).sum()))


@dataclass(frozen=True)
class LetThrough:
    """Failed Returns (Outbound succeeded) and those that ended on an executed STOP: a STOP
    the verifier let through (accepted, forced or, in the defect's ablation, accepted after
    its deferrals) or, on rows without a verifier, the policy's own."""

    n_failed: int
    n_on_stop: int


def let_through_stops(
    outbound_success, return_success, return_end_reason, infrastructure_failure=None
) -> LetThrough:
    """All [N] (end reasons: rtnav.protocol END_*). The paper's online row: 18 of its 22
    failures ended on such a STOP (docs/method.md, "Headline results")."""
    out = _bool("outbound_success", outbound_success)
    ret = _bool("return_success", return_success)
    end = _vector("return_end_reason", return_end_reason)
    _same_length(outbound_success=out, return_success=ret, return_end_reason=end)
    failed = out & ~ret & navigation_rows(infrastructure_failure, out.shape[0])
    return LetThrough(int(failed.sum()), int((failed & (end == END_STOP)).sum()))


# ----------------------------------------------------------------------------- paired tests


@dataclass(frozen=True)
class McNemar:
    """Exact two-sided McNemar test of paired binary outcomes a and b."""

    n: int  # pairs
    both: int
    neither: int
    only_a: int  # a succeeded, b failed
    only_b: int
    p_value: float  # binomial test of only_b among the discordant pairs, p = 0.5
    rate_a: float
    rate_b: float


def mcnemar_exact(a, b) -> McNemar:
    """Exact two-sided McNemar on paired outcomes a, b [N] bool (p = 1 with no discordance)."""
    a_ = _bool("a", a)
    b_ = _bool("b", b)
    n = _same_length(a=a_, b=b_)
    only_a, only_b = int((a_ & ~b_).sum()), int((~a_ & b_).sum())
    discordant = only_a + only_b
    p = 1.0 if discordant == 0 else float(binomtest(only_b, discordant, 0.5).pvalue)
    return McNemar(
        n=n,
        both=int((a_ & b_).sum()),
        neither=int((~a_ & ~b_).sum()),
        only_a=only_a,
        only_b=only_b,
        p_value=p,
        rate_a=_mean(a_),
        rate_b=_mean(b_),
    )


def paired_return_test(
    outbound_a, return_a, outbound_b, return_b, infrastructure_a=None, infrastructure_b=None
) -> McNemar:
    """McNemar on Return success over the common-Outbound subset (both Outbounds succeeded).
    All [N] bool, row i the same episode under configurations a and b; pairs in which either
    row is an infrastructure failure (infrastructure_a/_b [N] bool or None) are left out."""
    oa, ob = _bool("outbound_a", outbound_a), _bool("outbound_b", outbound_b)
    ra, rb = _bool("return_a", return_a), _bool("return_b", return_b)
    n = _same_length(outbound_a=oa, outbound_b=ob, return_a=ra, return_b=rb)
    keep = navigation_rows(infrastructure_a, n) & navigation_rows(infrastructure_b, n)
    common = oa & ob & keep
    return mcnemar_exact(ra[common], rb[common])


# ----------------------------------------------------------------------------- reasons


def reason_table(codes, groups=None, family: str | None = None) -> dict[str, dict[str, tuple]]:
    """Counts and shares of reason codes per group (configuration).

    codes [N] int; groups [N] of labels (None: one group "all"); family ('arbiter', 'hint',
    ...) keeps only that family's codes and lists all of them, zeros included. Returns
    {group: {code name: (count, share of the group's kept rows)}}.
    """
    c = _vector("codes", codes).astype(np.int64)
    g = np.full(c.shape, "all", object) if groups is None else _vector("groups", groups, object)
    _same_length(codes=c, groups=g)
    for code in np.unique(c):
        name_of(int(code))
    order = list(dict.fromkeys(g.tolist()))
    if family is not None:
        listed = [int(r) for r in codes_of(family)]
        keep = np.isin(c, listed)
        c, g = c[keep], g[keep]
    table: dict[str, dict[str, tuple]] = {}
    for group in order:
        cg = c[g == group]
        present = listed if family is not None else sorted(np.unique(cg).tolist())
        total = cg.shape[0]
        table[str(group)] = {
            name_of(code): (
                int((cg == code).sum()),
                float((cg == code).sum() / total) if total else float("nan"),
            )
            for code in present
        }
    return table


def format_reason_table(table: dict[str, dict[str, tuple]]) -> str:
    """Plain-text table: one line per reason, one 'count (share%)' column per group."""
    groups = list(table)
    names = list(dict.fromkeys(n for g in groups for n in table[g]))
    width = max([len("reason")] + [len(n) for n in names])
    cols = [max(len(g), 14) for g in groups]
    lines = [
        "  ".join(["reason".ljust(width)] + [g.rjust(w) for g, w in zip(groups, cols, strict=True)])
    ]
    for name in names:
        cells = []
        for g, w in zip(groups, cols, strict=True):
            count, share = table[g].get(name, (0, 0.0))
            cells.append(f"{count} ({100 * share:.1f}%)".rjust(w))
        lines.append("  ".join([name.ljust(width)] + cells))
    return "\n".join(lines)


def override_correctness(overridden, agrees) -> tuple[int, int, float]:
    """Post-hoc: (overrides, overrides in the true directional class, share). [N] bool each."""
    o = _bool("overridden", overridden)
    a = _bool("agrees", agrees)
    _same_length(overridden=o, agrees=a)
    n, k = int(o.sum()), int((o & a).sum())
    return n, k, (k / n if n else float("nan"))
