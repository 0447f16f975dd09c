"""The reproduction report's Environment section: the device and package versions, and the
study's cost: each session's phase times, the borrowed cohort's pilot sessions (a study run
with --cohort-from), and every finished batch's wall time and device from the run manifests."""

from __future__ import annotations

import json
from pathlib import Path

from rtnav.reproduce.document import Document
from rtnav.reproduce.study import STUDY


def _session_rows(sessions: list[dict]) -> list[list]:
    return [
        [k + 1, (s.get("environment") or {}).get("device_kind", "-"), phase, f"{v:.1f}"]
        for k, s in enumerate(sessions)
        for phase, v in (s.get("timings") or {}).items()
    ]


def borrowed_sessions(out: Path, study: dict) -> list[list]:
    """Session rows of the study whose cohort this one borrowed (found at its recorded path,
    or beside `out` under the same folder name); [] when none was borrowed or it is gone."""
    source = (study["plan"].get("cohort_from") or {}).get("study")
    if not source:
        return []
    for folder in (Path(source), Path(out).parent / Path(source).name):
        path = folder / STUDY
        if path.is_file():
            old = json.loads(path.read_text())
            sessions = old.get("sessions") or [
                {"environment": old.get("environment"), "timings": old.get("timings", {})}
            ]
            return _session_rows(sessions)
    return []


def _batch_cost(out: Path, study: dict) -> list[list]:
    """Per body and run: finished batches, their episodes, the sum of their recorded wall
    times ("-" when a batch predates the record) and the devices they ran on."""
    rows = []
    for body, run in study["runs"].items():
        for label, folder in run["dirs"].items():
            path = out / folder / "manifest.json"
            batches = json.loads(path.read_text())["batches"] if path.exists() else {}
            secs = [b.get("seconds") for b in batches.values()]
            total = f"{sum(secs):.1f}" if secs and None not in secs else "-"
            eps = sum(int(b.get("episodes", 0)) for b in batches.values())
            devices = sorted({b.get("device") or "not recorded" for b in batches.values()})
            rows.append([body, label, len(batches), eps, total, ", ".join(devices) or "-"])
    return rows


def environment_section(doc: Document, study: dict, out: Path) -> None:
    """The report's Environment section: device, versions, cost per session and per batch."""
    env = study["environment"]
    doc.h("Environment")
    doc.p(
        f"Device: {env['device_kind']} ({env['backend']}, {env['device_count']} device(s)); "
        f"host CPUs {env['host_cpus']}, load average at start {env['load_average']}; Python "
        f"{env['python']}; {env['platform']}; commit {env['commit'] or 'unknown'}; "
        f"started {env['utc']}."
    )
    doc.table(["package", "version"], [[k, v or "-"] for k, v in env["versions"].items()])
    sessions = study.get("sessions") or [{"environment": env, "timings": study["timings"]}]
    doc.p(
        "Cost: each session's phases (a resumed study runs in several sessions; a session cut "
        "off mid-run records none for that run), then every finished batch's wall time from the "
        "run manifests (compilation falls in each session's first batch)."
    )
    doc.table(["session", "device", "phase", "wall s"], _session_rows(sessions))
    borrowed = borrowed_sessions(out, study)
    if borrowed:
        source = study["plan"]["cohort_from"]["study"]
        doc.p(
            f"The cohort was borrowed from the study in {source} (its cohorts.json, SHA-256 "
            "recorded in the plan): this study's cohorts_s only read it. The pilots that chose "
            "the cohort ran in that study's sessions:"
        )
        doc.table(["session there", "device", "phase", "wall s"], borrowed)
    columns = ["body", "run", "batches", "episodes", "batch wall s (sum)", "devices"]
    doc.table(columns, _batch_cost(out, study))
    doc.h("Resolved configuration", 3)
    doc.pre(json.dumps(study["plan"], indent=1, sort_keys=True))
