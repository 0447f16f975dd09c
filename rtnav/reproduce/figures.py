"""The study's figures (matplotlib PNGs) from a body's analysed tables: arrival vs success per
configuration, final distance to s0 of failed Returns, four Return trajectory panels over the
floor plan, reliability diagrams, and the guard-threshold sweep's authorised fraction vs
wrong overrides. Each function writes one file and returns its path; a figure whose data is
missing from the run (e.g. no online row) is not drawn and `draw_all` says why."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from rtnav.envs.scenes import make_scene  # noqa: E402
from rtnav.envs.scenes.scene import FURNITURE, WALL, Scene  # noqa: E402
from rtnav.evaluation.metrics import SUCCESS_RADIUS  # noqa: E402
from rtnav.reproduce import paper_figures as paper  # noqa: E402
from rtnav.reproduce.decision_tables import anchor_positions, return_path  # noqa: E402
from rtnav.viz.scene_view import box_corners  # noqa: E402

DPI = 110
_BOX = {WALL: "#4a4a4a", FURNITURE: "#b07a4a"}
_PAIR_COLOURS = ("#e66101", "#1f78b4")  # the paper's orange (language-only) and blue (hint)


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _pct(x) -> float:
    return np.nan if x is None else 100.0 * x


def arrival_success(rows: list[dict], path: Path, title: str) -> Path:
    """Grouped bars of AR and SR (Return given Outbound, %) per configuration with their 95%
    CIs; the paper's AR/SR as markers where it has the row."""
    names = [r["configuration"] for r in rows]
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(max(7, 1.1 * len(names) + 2), 4.6))
    for k, (key, label, colour) in enumerate(
        (("ar", "arrival (AR)", "#9ecae1"), ("sr", "success (SR)", "#3182bd"))
    ):
        val = np.array([_pct(r[key]) for r in rows])
        ci = np.array([[_pct(v) for v in (r[f"{key}_ci"] or (None, None))] for r in rows])
        err = np.abs(np.stack([val - ci[:, 0], ci[:, 1] - val]))
        ax.bar(x + (k - 0.5) * 0.38, val, 0.38, color=colour, label=label)
        ax.errorbar(x + (k - 0.5) * 0.38, val, yerr=np.nan_to_num(err), fmt="none", c="k", lw=0.8)
        ref = [paper.table_one_row(n) for n in names]
        pv = np.array([np.nan if p is None or getattr(p, key) is None else getattr(p, key)
                       for p in ref])  # fmt: skip
        ax.scatter(x + (k - 0.5) * 0.38, pv, marker="D", s=28, facecolors="none",
                   edgecolors="#b2182b", zorder=4, label="paper" if k else None)  # fmt: skip
    ax.set_xticks(x, names, rotation=25, ha="right")
    ax.set_ylabel("% of episodes with Outbound success")
    ax.set_ylim(0, 118)
    ax.set_title(title)
    ax.legend(fontsize=8, loc="upper center", ncol=3)
    fig.tight_layout()
    return _save(fig, path)


def failure_distances(failures: dict[str, dict], path: Path, title: str) -> Path:
    """Final distance to s0 (m) of every Return that failed after a successful Outbound, one
    row per configuration; dashed: the 3.0 m success radius (left of it: arrived without a
    valid STOP)."""
    names = list(failures)
    fig, ax = plt.subplots(figsize=(7.5, 0.5 * len(names) + 1.8))
    rng = np.random.default_rng(0)  # vertical jitter only, for legibility
    for i, name in enumerate(names):
        d = np.asarray(failures[name]["distances"], np.float64)
        ax.scatter(d, i + rng.uniform(-0.18, 0.18, d.size), s=12, alpha=0.7, color="#3182bd")
        if d.size:
            ax.plot([np.median(d)] * 2, [i - 0.3, i + 0.3], c="k", lw=1.5)
    ax.axvline(SUCCESS_RADIUS, ls="--", c="#b2182b", lw=1, label="3.0 m success radius")
    ax.set_yticks(range(len(names)), [f"{n} (n={failures[n]['n']})" for n in names])
    ax.set_xlabel("final distance to s0 (m); bar: median")
    ax.set_xlim(left=0)
    ax.invert_yaxis()
    ax.set_title(title)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return _save(fig, path)


def _floor(ax, scene: Scene) -> None:
    for room in scene.rooms:
        x0, y0, x1, y1 = room.rect
        shade = "#eef3fb" if room.kind == "corridor" else "#f7f4ee"
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, color=shade, zorder=0))
    for box, kind in zip(scene.boxes, scene.box_kind, strict=True):
        ax.add_patch(Polygon(box_corners(box), closed=True, color=_BOX.get(int(kind), "#6a6a8a")))


def _outbound_path(steps: dict, episode_id: int) -> np.ndarray:
    sel = (steps["leg"] == "outbound") & (steps["episode_id"] == episode_id)
    order = np.argsort(steps["t"][sel], kind="stable")
    return np.stack([steps["x"][sel][order], steps["y"][sel][order]], axis=1)


def trajectories(
    picks: list[dict],
    steps: dict,
    episodes_info: dict[int, dict],
    pair: tuple[str, str],
    memory_configs: list[str],
    path: Path,
    title: str,
) -> Path:
    """2 x 2 panels, one episode per outcome combination of the pair: the floor plan, the
    Outbound path, the anchors (true positions, from the decision log), s0, and both
    configurations' Return decision positions. episodes_info: id -> cohorts.json entry."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 11))
    word = {True: "success", False: "failure"}
    for ax, pick in zip(axes.ravel(), picks, strict=False):
        sa, sb = pick["outcome"]
        head = f"{pair[0]} {word[sa]} / {pair[1]} {word[sb]}"
        e = pick["episode_id"]
        if e is None:
            ax.text(0.5, 0.5, "no episode with this outcome pair", ha="center", va="center")
            ax.set_title(head, fontsize=9)
            ax.set_axis_off()
            continue
        info = episodes_info[int(e)]
        scene = make_scene(info["family"], info["scene_seed"])
        _floor(ax, scene)
        out = _outbound_path(steps, e)
        if len(out):
            ax.plot(out[:, 0], out[:, 1], "--", c="#7f7f7f", lw=1, label="Outbound")
            ax.plot(*out[0], "*", c="#ffd92f", mec="k", ms=16, zorder=6, label="s0")
        _, anchors = anchor_positions(steps, e, memory_configs)
        if len(anchors):
            ax.scatter(anchors[:, 0], anchors[:, 1], s=14, c="#4d4d4d", marker="s", zorder=4,
                       label="anchors")  # fmt: skip
        for name, colour in zip(pair, _PAIR_COLOURS, strict=True):
            p = return_path(steps, name, e)
            if len(p):
                ax.plot(p[:, 0], p[:, 1], "-", c=colour, lw=1.6, label=f"{name} Return", zorder=5)
                ax.plot(*p[-1], "o", c=colour, ms=6, zorder=6)
        pts = np.concatenate([out, anchors, *[return_path(steps, n, e) for n in pair]])
        if len(pts):
            lo, hi = pts.min(axis=0) - 2.0, pts.max(axis=0) + 2.0
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(f"{head}\nepisode {e} ({info['family']}), divergence "
                     f"{pick['divergence_m']:.2f} m", fontsize=9)  # fmt: skip
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def reliability_diagrams(rel: dict[str, dict], path: Path, title: str) -> Path:
    """One panel per head (pose, bearing, distance): observed share of good estimates vs mean
    predicted reliability per bin, one line per online-estimate configuration."""
    heads = ("pose", "bearing", "distance")
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.4))
    for ax, head in zip(axes, heads, strict=True):
        ax.plot([0, 1], [0, 1], ":", c="#999999", lw=1)
        for name, per in rel.items():
            h = per[head]
            bins = [b for b in h["diagram"] if b["count"]]
            if not bins:
                continue
            xs = [b["mean_prob"] for b in bins]
            ys = [b["frequency"] for b in bins]
            ece = h["ece"]
            label = f"{name} (n={h['n']}, ECE {ece:.3f})" if ece is not None else name
            ax.plot(xs, ys, "o-", ms=4, label=label)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        ax.set_xlabel(f"predicted r_{head}")
        ax.set_ylabel("observed share good")
        ax.set_title(head)
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def sweep_pareto(rows: list[dict], path: Path, title: str) -> Path:
    """Authorised fraction (Return decisions with the hint shown) vs share of executed
    overrides that were wrong, one point per guard setting; the line joins the Pareto rows.
    The paper's online point (600/1,579 authorised, 6/130 wrong) for reference."""
    fig, ax = plt.subplots(figsize=(7, 5))
    x = np.array([_pct(r["authorised_share"]) for r in rows])
    y = np.array([_pct(r["wrong_override_share"]) for r in rows])
    ax.scatter(x, y, s=30, c="#3182bd", zorder=3)
    for r, xi, yi in zip(rows, x, y, strict=True):
        t = r["thresholds"]
        label = "no guard" if t is None else "/".join(f"{v:g}" for v in t)
        ax.annotate(label, (xi, yi), textcoords="offset points", xytext=(4, 4), fontsize=7)
    front = sorted((xi, yi) for r, xi, yi in zip(rows, x, y, strict=True) if r["pareto"])
    if front:
        ax.plot(*zip(*front, strict=True), "-", c="#3182bd", lw=1, label="Pareto front")
    px = 100 * paper.AUTHORISED_STEPS / paper.ARBITER_N["online"]
    py = 100 * (paper.OVERRIDES_EXECUTED - paper.OVERRIDES_CORRECT) / paper.OVERRIDES_EXECUTED
    ax.scatter([px], [py], marker="D", s=36, facecolors="none", edgecolors="#b2182b",
               label="paper (online)")  # fmt: skip
    ax.set_xlabel("authorised fraction of Return decisions (%)")
    ax.set_ylabel("wrong overrides (% of executed overrides)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def draw_all(
    tables_: dict, data, cohorts: dict, config: dict, folder: Path, body: str
) -> tuple[dict[str, Path], dict[str, str]]:
    """Every figure of one body into `folder`: ({figure: path}, {figure: why not drawn})."""
    drawn, skipped = {}, {}
    tag = f" ({body} body)"
    drawn["arrival_success"] = arrival_success(
        tables_["table_one"], folder / f"{body}_arrival_success.png",
        "Return arrival vs success given Outbound" + tag,
    )  # fmt: skip
    drawn["failure_distance"] = failure_distances(
        tables_["failures"], folder / f"{body}_failure_distance.png",
        "Final distance to s0 of failed Returns" + tag,
    )  # fmt: skip
    pair = tuple(config["trajectory_pair"])
    picks = tables_["trajectories"]
    if picks and any(p["episode_id"] is not None for p in picks):
        info = {e["episode_id"]: e for e in cohorts["cohort"]}
        drawn["trajectories"] = trajectories(
            picks, data.steps, info, pair, tables_["memory_configurations"],
            folder / f"{body}_trajectories.png", f"Return trajectories, {pair[0]} vs {pair[1]}"
            + tag,
        )  # fmt: skip
    else:
        skipped["trajectories"] = f"the run has no Outbound success under both of {pair}"
    if tables_["reliability"]:
        drawn["reliability"] = reliability_diagrams(
            tables_["reliability"], folder / f"{body}_reliability.png",
            "Reliability of the route estimate over Return decisions" + tag,
        )  # fmt: skip
    else:
        skipped["reliability"] = "no online-estimate configuration in the run"
    if tables_["sweep"]:
        drawn["sweep"] = sweep_pareto(
            tables_["sweep"], folder / f"{body}_sweep.png",
            "Guard-threshold sweep: authorisation vs wrong overrides" + tag,
        )  # fmt: skip
    else:
        skipped["sweep"] = "fewer than two guard settings (sweep rows, online, no_gate) in the run"
    return drawn, skipped
