"""Ablations of a reproduction study: other studies of the same episodes (`rtnav reproduce
--cohort-from`), each changing one thing about the world, the policy or the body, compared with
the base study on those episodes.

For every ablation study and every configuration both ran, the Return SR under the base and
under the ablation on the episodes whose Outbound succeeded in both (exact McNemar, paired
bootstrap CI); and, per study and per scene family, the gap between two rows of one study
(default geometry_only - online), the paper's ordering that the base study did not reproduce.
Only the episode tables are read (a committed study without its step tables compares too).
An `rtnav eval` run folder may stand for a study (one body; the same episodes are required,
row by row), so a two-run A/B of a setting reads the same way.

Labels: the base study's rows keep their names; an ablation's rows are "<name> [<label>]", where
the label is the ablation folder's name without a leading "ablate_".
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from rtnav.evaluation.results import is_run_dir, settings_diff, write_json
from rtnav.reproduce import bootstrap
from rtnav.reproduce.analysis import jsonable, read_run
from rtnav.reproduce.document import Document, to_html, to_markdown
from rtnav.reproduce.study import COHORTS, STUDY
from rtnav.reproduce.tables import Outcomes, contrasts, outcomes

GAP = ("online", "geometry_only")  # the paper: online 54.3 % -> geometry-only 23.9 %
MD, HTML, JSON = "ABLATIONS.md", "ablations.html", "ablations.json"


_RUN_ONLY = ("configurations", "stand_ins", "reliability_model")  # config.json, not settings


def _study(folder: Path) -> dict:
    """study.json of a study folder, or the same shape for an `rtnav eval` run folder (its
    config.json's settings; one body, the run itself as its main run)."""
    path = Path(folder) / STUDY
    if not path.is_file() and is_run_dir(Path(folder)):
        config = json.loads((Path(folder) / "config.json").read_text())
        settings = {k: v for k, v in config.items() if k not in _RUN_ONLY}
        body = str(config.get("body", "kinematic"))
        run = {"dirs": {"main": "."}, "stand_ins": config.get("stand_ins")}
        return {"plan": {"settings": settings}, "runs": {body: run}}
    if not path.is_file():
        raise ValueError(f"{folder}: no {STUDY} (not a reproduction study or an eval run)")
    study = json.loads(path.read_text())
    if not isinstance(study, dict) or "settings" not in (study.get("plan") or {}):
        raise ValueError(f"{folder}: {STUDY} holds no study plan")
    if not study.get("runs"):
        raise ValueError(f"{folder}: the study has no finished body run yet")
    return study


def cohort_sha(folder: Path, study: dict) -> str | None:
    """SHA-256 of the cohorts.json the study's episodes came from (the borrowed one's); None
    for an eval run (its episodes are checked row by row instead)."""
    if not (Path(folder) / COHORTS).is_file():
        return None
    borrowed = (study["plan"].get("cohort_from") or {}).get("cohorts_sha256")
    if borrowed:
        return borrowed
    return hashlib.sha256((Path(folder) / COHORTS).read_bytes()).hexdigest()


def label_of(folder: Path) -> str:
    name = Path(folder).resolve().name
    return name.removeprefix("ablate_") or name


def ran_with(study: dict, body: str) -> dict[str, str]:
    """The policy and body descriptions a study's run recorded (its stand-ins)."""
    ran = study["runs"][body].get("stand_ins") or {}
    return {k: str((ran.get(k) or {}).get("description", "not recorded"))
            for k in ("policy", "body")}  # fmt: skip


def devices(folder: Path, study: dict, body: str) -> list[str]:
    """The devices the body's main run's batches ran on (its manifest)."""
    main = Path(folder) / study["runs"][body]["dirs"]["main"] / "manifest.json"
    batches = json.loads(main.read_text()).get("batches", {}) if main.is_file() else {}
    return sorted({str(b.get("device") or "not recorded") for b in batches.values()})


def what_changed(base: dict, other: dict, body: str, base_body: str) -> list[str]:
    """The settings an ablation changed (`key: base -> ablation`), and its body if another."""
    changed = settings_diff(base["plan"]["settings"], other["plan"]["settings"])
    if body != base_body:
        changed.insert(0, f"body: {base_body} -> {body}")
    return changed


def _episodes(folder: Path, study: dict, body: str) -> dict[str, np.ndarray]:
    try:
        main = Path(folder) / study["runs"][body]["dirs"]["main"]
    except (KeyError, TypeError):
        raise ValueError(f"{folder}: {STUDY} names no main run of body {body}") from None
    return read_run(main, "episodes")


def _families(episodes: dict[str, np.ndarray], ids: np.ndarray) -> np.ndarray:
    """[N] scene family of each episode id in `ids` ("-" for a table without families)."""
    if "family" not in episodes:
        return np.full(len(ids), "-", dtype=object)
    first = {}
    for i, f in zip(episodes["episode_id"].tolist(), episodes["family"].tolist(), strict=True):
        first.setdefault(i, f)
    return np.array([first[i] for i in ids.tolist()], dtype=object)


def _renamed(name: str, label: str) -> str:
    return f"{name} [{label}]"


def merged(parts: list[tuple[dict[str, np.ndarray], str]], names: list[str]) -> Outcomes:
    """One Outcomes over several studies' episode tables on the same episodes: a part's rows
    are renamed "<row> [<suffix>]" (no suffix: names kept). ValueError when the studies ran
    different episodes."""
    cols = {}
    for episodes, suffix in parts:
        config = episodes["configuration"].astype(object)
        if suffix:
            config = np.array([_renamed(c, suffix) for c in config.tolist()], dtype=object)
        for k, v in {**episodes, "configuration": config}.items():
            cols.setdefault(k, []).append(v)
    table = {k: np.concatenate(v) for k, v in cols.items() if len(v) == len(parts)}
    wanted = [_renamed(n, s) if s else n for _, s in parts for n in names]
    return outcomes(table, wanted)


def _subset(o: Outcomes, mask: np.ndarray) -> Outcomes:
    arrays = {k: getattr(o, k)[:, mask] for k in ("outbound", "success", "arrival", "infra")}
    arrays.update(distance=o.distance[:, mask], end_reason=o.end_reason[:, mask])
    return replace(o, ids=o.ids[mask], **arrays)


def _rate(o: Outcomes, name: str) -> dict:
    i = o.index(name)
    den = o.outbound[i] & ~o.infra[i]
    k, n = int((o.success[i] & den).sum()), int(den.sum())
    return {"successes": k, "outbound": n, "sr": k / n if n else None}


def _gaps(o: Outcomes, pairs: list[tuple[str, str]], families: np.ndarray, resamples, seed):
    """The gap contrasts on every episode, then per family."""
    w = bootstrap.weights(len(o.ids), resamples, seed)
    rows = {"all": contrasts(o, pairs, w)}
    for fam in sorted(set(families.tolist())) if len(set(families.tolist())) > 1 else ():
        mask = families == fam
        sub = _subset(o, mask)
        rows[fam] = contrasts(sub, pairs, bootstrap.weights(int(mask.sum()), resamples, seed))
    return rows


def compare(
    base: Path, others: list[Path], gap: tuple[str, str] | None = GAP, resamples: int = 2000,
    seed: int = 0,
) -> dict:  # fmt: skip
    """The comparison record (module docstring); gap None: no gap rows. ValueError when a
    study is not of the base's episodes, or shares no configuration with it."""
    base = Path(base)
    b_study = _study(base)
    sha = cohort_sha(base, b_study)
    base_bodies = list(b_study["runs"])
    record = {"base": str(base), "cohorts_sha256": sha, "gap": list(gap or ()), "ablations": []}
    base_tables = {body: _episodes(base, b_study, body) for body in base_bodies}
    for folder in others:
        study = _study(folder)
        theirs_sha = cohort_sha(folder, study)
        if sha is not None and theirs_sha is not None and theirs_sha != sha:
            raise ValueError(f"{folder}: not a study of {base}'s episodes (another cohort)")
        label = label_of(folder)
        for body in study["runs"]:
            base_body = body if body in base_tables else base_bodies[0]
            mine, theirs = base_tables[base_body], _episodes(folder, study, body)
            ran_here = set(mine["configuration"].tolist())
            shared = [n for n in dict.fromkeys(theirs["configuration"].tolist()) if n in ran_here]
            if not shared:
                raise ValueError(f"{folder}: no configuration in common with {base}")
            o = merged([(mine, ""), (theirs, label)], shared)
            w = bootstrap.weights(len(o.ids), resamples, seed)
            rows = contrasts(o, [(n, _renamed(n, label)) for n in shared], w)
            for r in rows:
                r["base"] = _rate(o, r["a"])
                r["ablation"] = _rate(o, r["b"])
            both = [gap, tuple(_renamed(n, label) for n in gap)] if gap else []
            pairs = [(a, b) for a, b in both if a in o.names and b in o.names]
            record["ablations"].append(
                {
                    "study": str(folder), "label": label, "body": body, "base_body": base_body,
                    "changed": what_changed(b_study, study, body, base_body),
                    "stand_ins": ran_with(study, body),
                    "devices": {"base": devices(base, b_study, base_body),
                                "ablation": devices(folder, study, body)},
                    "rows": rows,
                    "gaps": _gaps(o, pairs, _families(mine, o.ids), resamples, seed),
                }
            )  # fmt: skip
    return jsonable(record)


def _cohort_words(sha: str | None) -> str:
    if sha is None:
        return "the same episode ids, checked row by row"
    return f"cohorts.json SHA-256 {sha[:12]}..."


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def _delta(r: dict) -> str:
    lo, hi = r.get("delta_ci") or (None, None)
    d = 100 * (r["sr_b"] - r["sr_a"])
    ci = "" if lo is None or hi is None else f" [{100 * lo:+.1f}, {100 * hi:+.1f}]"
    return f"{d:+.1f}{ci}"


def document(record: dict) -> Document:
    """ABLATIONS.md / ablations.html of a comparison record."""
    doc = Document("Ablations of the reproduction study on the same episodes")
    doc.p(
        f"Base study: {record['base']}. Every ablation below is a study of the same cohort "
        f"({_cohort_words(record['cohorts_sha256'])}), run with one change; "
        "Return SR is over the episodes whose Outbound succeeded, paired tests over the "
        "episodes whose Outbound succeeded under both (exact McNemar; 95% paired bootstrap "
        "CI of the difference in points)."
    )
    doc.h("Each row under each ablation")
    rows = []
    for ab in record["ablations"]:
        for r in ab["rows"]:
            name = r["a"]
            moved = ab.get("devices") or {}
            where = moved.get("base") != moved.get("ablation")
            device = (f"; device: {', '.join(moved['base'])} -> {', '.join(moved['ablation'])}"
                      if where else "")  # fmt: skip
            rows.append([
                ab["label"], ("; ".join(ab["changed"]) or "nothing") + device, name,
                f"{_pct(r['base']['sr'])} ({r['base']['successes']}/{r['base']['outbound']})",
                f"{_pct(r['ablation']['sr'])} "
                f"({r['ablation']['successes']}/{r['ablation']['outbound']})",
                r["pairs"], _delta(r), f"{r['only_a']}/{r['only_b']}", f"{r['p']:.3g}",
            ])  # fmt: skip
    doc.table(
        ["ablation", "changed", "configuration", "SR base %", "SR ablation %", "pairs",
         "ablation - base, points [95% CI]", "discordant base-only/ablation-only", "p"],
        rows,
    )  # fmt: skip
    doc.p("A setting shown as null is the value the policy or body was fitted with.")
    seen = dict.fromkeys(
        f"{ab['label']}: policy {ab['stand_ins']['policy']}; body {ab['stand_ins']['body']}"
        for ab in record["ablations"]
    )
    doc.p(
        "What ran (stand-ins, not the paper's VLA or robot where they say so): " + " | ".join(seen)
    )
    if record["gap"]:
        _gap_section(doc, record)
    return doc


def _gap_section(doc: Document, record: dict) -> None:
    a, b = record["gap"]
    doc.h(f"The gap {b} - {a} under each world, per scene family")
    if tuple(record["gap"]) == GAP:
        doc.p(
            f"The paper: {a} 54.3 % -> {b} 23.9 % (n = 46, p = 0.009), a negative gap. A "
            "positive gap here means the ablated world still lacks what made the paper's "
            "geometry-only following fail."
        )
    rows, seen = [], set()
    for ab in record["ablations"]:
        for fam, found in ab["gaps"].items():
            for g in found:
                if not g.get("ran"):
                    continue
                world = ab["label"] if g["a"] == _renamed(a, ab["label"]) else "base"
                key = (world, ab["base_body"] if world == "base" else ab["body"], fam)
                if key in seen:
                    continue
                seen.add(key)
                rows.append([world, key[1], fam, g["pairs"], _pct(g["sr_a"]), _pct(g["sr_b"]),
                             _delta(g), f"{g['p']:.3g}"])  # fmt: skip
    rows.sort(key=lambda r: r[0] != "base")  # the base world first; stable otherwise
    doc.table(["world", "body", "family", "pairs", f"SR {a} %", f"SR {b} %",
               f"{b} - {a}, points [95% CI]", "p"], rows)  # fmt: skip


def write(record: dict, out: Path) -> dict[str, Path]:
    """ablations.json, ABLATIONS.md and ablations.html into `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = document(record)
    paths = {"json": out / JSON, "md": out / MD, "html": out / HTML}
    write_json(paths["json"], record)
    paths["md"].write_text(to_markdown(doc, out))
    paths["html"].write_text(to_html(doc))
    return paths
