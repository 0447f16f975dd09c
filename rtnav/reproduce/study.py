"""Running a reproduction study: per body, one batched run of every available configuration
of the plan (Table I rows and the guard-threshold sweep, all returning from the same Outbound)
and one one-way run.

The one-way run is rtnav.evaluation.runner.run with the cohort's reverse episodes and the pilot
episodes under the single one-way configuration (language-only): a reverse episode's Outbound leg IS
the standalone one-way run of that route (it starts from the reverse episode's start, with its
instruction, without a preceding Outbound or route memory), and the report reads only its
Outbound columns; the Return legs the runner adds to them are not used. A pilot episode's
two legs are its round trip. (The runner has no Outbound-only mode; with one, these Return
legs could be skipped.)

Layout of `out/`:
    study.json        plan, resolved configurations (and the names not available), bodies,
                      settings, environment, timings
    cohorts.json      how the cohort and the pilot were chosen (rtnav.reproduce.study_cohorts)
    <body>/main/      rtnav.evaluation.results.RunDir of the batched run
    <body>/oneway/    rtnav.evaluation.results.RunDir of the one-way run
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from rtnav import build
from rtnav import settings as settings_mod
from rtnav.evaluation.cohort import outbound_walk
from rtnav.evaluation.results import RunDir, write_json
from rtnav.evaluation.runner import Engine, RunnerConfig, run
from rtnav.reproduce.bodies import make_body
from rtnav.reproduce.environment import environment
from rtnav.reproduce.study_cohorts import StudyCohorts, build_cohorts
from rtnav.reproduce.study_plan import Resolved, StudyConfig, resolve_one, resolve_plan

STUDY = "study.json"
COHORTS = "cohorts.json"
PILOTS_PARTIAL = "pilots.partial.json"  # the pilot batches of a cohort being chosen
# EvalSettings keys that `rtnav eval` uses and a study replaces by its own plan.
_EVAL_ONLY = ("family", "episodes", "configurations", "cohort")


def make_policy(name: str, s: settings_mod.EvalSettings | None = None):
    """The policy of a study by name (surrogate: the behavioural surrogate, not a VLM, with the
    settings' [surrogate] overrides if any)."""
    from rtnav.policies.oracle_expert import OracleExpert
    from rtnav.policies.surrogate import SurrogatePolicy

    if name == "surrogate":
        return SurrogatePolicy(overrides=s.surrogate if s is not None else None)
    if name == "oracle_expert":
        return OracleExpert()
    raise ValueError(f"unknown policy {name!r}; choose from surrogate, oracle_expert")


def study_settings(config: StudyConfig, path: Path | None = None) -> settings_mod.EvalSettings:
    """rtnav.settings defaults <- TOML file <- the study's policy, seed and batch sizes."""
    s = settings_mod.load(path, {"policy": config.policy, "seed": config.seed})
    runner = RunnerConfig(
        batch_episodes=config.batch_size, block_chunks=config.block_chunks, seed=config.seed
    )
    return replace(s, runner=runner)


def settings_record(s: settings_mod.EvalSettings) -> dict:
    d = s.to_dict()
    return {k: v for k, v in d.items() if k not in _EVAL_ONLY}


def body_engine(s: settings_mod.EvalSettings, body) -> Engine:
    """The runner's engine of the settings with `body` (fresh compile caches)."""
    engine = build.make_engine(s, make_policy(s.policy, s), s.runner)
    return replace(engine, body=body, _blocks={}, _host_steps={}, _placed={}, _start=None)


def run_dirs(out: Path, body: str) -> tuple[Path, Path]:
    """(main run, one-way run) directories of a body."""
    return Path(out) / body / "main", Path(out) / body / "oneway"


def _episode_keys(episodes) -> list[list]:
    return [[int(e.episode_id), e.family, int(e.scene_seed)] for e in episodes]


def plan_record(config: StudyConfig, resolved: Resolved, s, bodies: dict) -> dict:
    """What the study is (compared on --resume): plan, configurations, settings, bodies."""
    return {
        "study": config.to_dict(),
        "configurations": [c.to_dict() for c in resolved.table],
        "sweep": [c.to_dict() for c in resolved.sweep],
        "unavailable": resolved.unavailable,
        "settings": settings_record(s),
        "bodies": bodies,
    }


def _check_out(out: Path, record: dict, resume: bool) -> list[str] | None:
    path = out / STUDY
    if not path.exists():
        if out.exists() and any(out.iterdir()) and not resume:
            raise ValueError(f"{out} exists and is not an rtnav reproduction study")
        return
    if not resume:
        raise ValueError(f"{out} already holds a study; pass --resume to continue it")
    saved = json.loads(path.read_text())
    mine, added = _without_added(saved.get("plan"), json.loads(json.dumps(record)))
    if saved.get("plan") != mine:
        from rtnav.evaluation.results import settings_diff

        differ = "; ".join(settings_diff(saved.get("plan") or {}, mine)[:5])
        raise ValueError(
            f"{out} holds a study of another plan or settings ({differ}); nothing was changed"
        )
    return added


def _without_added(saved, mine, where: str = ""):
    """(mine without the keys `saved` lacks, their dotted names): settings this build added
    since the study began (a resumed study keeps its plan; the session records them)."""
    if isinstance(saved, list) and isinstance(mine, list) and len(saved) == len(mine):
        both = enumerate(zip(saved, mine, strict=True))
        pairs = [_without_added(a, b, f"{where}{i}.") for i, (a, b) in both]
        return [p[0] for p in pairs], [n for p in pairs for n in p[1]]
    if not isinstance(saved, dict) or not isinstance(mine, dict):
        return mine, []
    kept, added = {}, []
    for k, v in mine.items():
        if k not in saved:
            added.append(f"{where}{k}")
            continue
        kept[k], more = _without_added(saved[k], v, f"{where}{k}.")
        added += more
    return kept, added


def run_study(
    config: StudyConfig,
    out: Path,
    bodies: list[str],
    resume: bool = False,
    settings_path: Path | None = None,
    progress_factory: Callable | None = None,
    log: Callable[[str], None] = lambda _: None,
    cohort_from: Path | None = None,
) -> dict:
    """Build the cohorts and run every available body (module docstring); returns the
    study.json record. Bodies not available in this build are recorded, not run; ValueError
    when none is available or `out` holds another study."""
    out = Path(out)
    resolved = resolve_plan(config)
    s = study_settings(config, settings_path)
    choices = {name: make_body(name, s) for name in bodies}
    body_info = {n: {"unavailable": c.unavailable} for n, c in choices.items()}
    if all(c.body is None for c in choices.values()):
        raise ValueError(
            "; ".join(
                f"body {n}: not available in this build ({c.unavailable})"
                for n, c in choices.items()
            )
        )
    record = plan_record(config, resolved, s, body_info)
    source = None
    if cohort_from is not None:
        source = borrowed_cohorts(config, Path(cohort_from))
        record["cohort_from"] = {"study": str(cohort_from), "cohorts_sha256": source[1]}
    added = _check_out(out, record, resume) or []
    if added:
        log(f"resume: settings added since the study began, at their values here: {added}")
        record = json.loads((out / STUDY).read_text())["plan"]  # the study keeps its plan
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    env = environment()
    # Each session of a resumed study keeps its own environment and phase times; the plan is
    # on disk before the pilots walk, so a study killed while piloting resumes only as itself.
    sessions = _previous_sessions(out) if resume else []
    sessions.append({"environment": env, "timings": timings, "settings_added": added})
    study = {
        "plan": record, "environment": env, "timings": timings, "sessions": sessions, "runs": {}
    }  # fmt: skip
    write_json(out / STUDY, study)
    tic = time.perf_counter()
    engines = {n: body_engine(s, c.body) for n, c in choices.items() if c.body is not None}
    if source is not None:  # another study's cohort: the same episodes, walked by its pilots
        cohorts = build_cohorts(config, saved=source[0])
        cohorts.record.update(pilot_body=source[0].get("pilot_body"), cohort_from=str(cohort_from))
        write_json(out / COHORTS, cohorts.record)
    else:
        cohorts = _cohorts(config, out, engines, resume, log)
    timings["cohorts_s"] = time.perf_counter() - tic
    write_json(out / STUDY, study)
    for name, choice in choices.items():
        if choice.body is None:
            log(f"body {name}: not available in this build ({choice.unavailable})")
            continue
        study["runs"][name] = _run_body(
            config, resolved, s, name, engines[name], cohorts, out, resume, progress_factory, log
        )
        timings.update({f"{name}_{k}": v for k, v in study["runs"][name].pop("timings").items()})
        write_json(out / STUDY, study)
    return study


COHORT_FIELDS = (
    "families", "episodes", "seed", "candidate_ratio", "pilot_ratio", "cohort", "cohort_pilots",
    "policy", "cohort_size", "per_family", "candidates_per_family", "pilot_size",
)  # fmt: skip
"""The plan fields that decide a study's episodes: a study may borrow another's cohort
(--cohort-from) only where they agree."""


def borrowed_cohorts(config: StudyConfig, source: Path) -> tuple[dict, str]:
    """(cohorts.json record, its SHA-256) of the study in `source`, for a study of `config` on
    the same episodes (an ablation); ValueError naming the fields where the plans differ."""
    import hashlib

    paths = {name: source / name for name in (STUDY, COHORTS)}
    for name, path in paths.items():
        if not path.exists():
            raise ValueError(f"--cohort-from {source}: no {name} (not a study, or not piloted yet)")
    theirs = json.loads(paths[STUDY].read_text())["plan"]["study"]
    mine = json.loads(json.dumps(config.to_dict()))
    differ = [k for k in COHORT_FIELDS if theirs.get(k) != mine.get(k)]
    if differ:
        raise ValueError(
            f"--cohort-from {source}: its cohort was chosen under other settings: "
            + ", ".join(f"{k} {theirs.get(k)!r} there, {mine.get(k)!r} here" for k in differ)
        )
    raw = paths[COHORTS].read_bytes()
    return json.loads(raw), hashlib.sha256(raw).hexdigest()


def _previous_sessions(out: Path) -> list[dict]:
    """The sessions an earlier study.json in `out` recorded (one, from its environment and
    timings, for a study written before sessions were kept; none without a study.json)."""
    path = out / STUDY
    if not path.exists():
        return []
    old = json.loads(path.read_text())
    if "sessions" in old:
        return list(old["sessions"])
    return [{"environment": old.get("environment"), "timings": old.get("timings", {})}]


def _cohorts(config: StudyConfig, out: Path, engines: dict, resume: bool, log) -> StudyCohorts:
    """The study's cohorts; a "selected" cohort's pilots are walked by the policy under test
    on the first body of the study, and every body evaluates that cohort. A resumed study
    reuses the choice its cohorts.json records (its plan was checked: same seeds, same
    choice) instead of walking the pilots again."""
    saved = out / COHORTS
    if config.cohort == "selected" and resume and saved.exists():
        record = json.loads(saved.read_text())
        cohorts = build_cohorts(config, saved=record)
        cohorts.record["pilot_body"] = record.get("pilot_body")
        return cohorts
    walker, pilot_body = None, next(iter(engines))
    if config.cohort == "selected":
        engine = engines[pilot_body]
        log(f"cohort: pilot Outbounds of the policy under test on body {pilot_body}")

        partial = out / PILOTS_PARTIAL
        cache = json.loads(partial.read_text()) if resume and partial.exists() else {}

        def walker(scenes, seed):
            walk = outbound_walk(engine, scenes, seed, config.batch_size)

            def cached(batch, stream):
                # Each pilot batch is saved as it finishes, so a study killed while piloting
                # resumes where it stopped (a batch's rows depend only on what they are).
                key = f"{seed}:{stream}:{batch[0].episode_id}:{len(batch)}"
                if key not in cache:
                    cols = walk(batch, stream)
                    cache[key] = {k: np.asarray(v).tolist() for k, v in cols.items()}
                    write_json(partial, cache)
                return {k: np.asarray(v) for k, v in cache[key].items()}

            return cached

    cohorts = build_cohorts(config, walker)
    if config.cohort == "selected":
        cohorts.record["pilot_body"] = pilot_body
    write_json(saved, cohorts.record)
    (out / PILOTS_PARTIAL).unlink(missing_ok=True)
    return cohorts


def _run_body(config, resolved, s, name, engine, cohorts: StudyCohorts, out, resume, bars, log):
    main_dir, oneway_dir = run_dirs(out, name)
    oneway_cfg = resolve_one(config.oneway_configuration)
    oneway_eps = cohorts.reverse + cohorts.pilot
    base = {"body": name, "settings": settings_record(s), "policy": s.policy}
    base["reliability_model"] = engine.reliability.name
    ran = build.stand_ins(s, build.describe_policy(engine.policy), engine.body, engine.reliability)
    base["stand_ins"] = ran
    runs = (
        ("main", main_dir, cohorts.cohort, resolved.run),
        ("oneway", oneway_dir, oneway_eps, [oneway_cfg]),
    )
    timings = {}
    info = {"reliability_model": engine.reliability.name, "stand_ins": ran, "dirs": {}}
    for label, folder, episodes, configs in runs:
        resolved_run = {
            **base,
            "run": label,
            "configurations": [c.to_dict() for c in configs],
            "episodes": _episode_keys(episodes),
        }
        rd = RunDir(folder, resolved_run, resume)
        log(
            f"body {name}, {label} run: {len(episodes)} episodes x {len(configs)} "
            f"configurations -> {folder}"
        )
        tic = time.perf_counter()
        run(engine, episodes, cohorts.scenes, configs, rd, progress_factory=bars)
        timings[f"{label}_s"] = time.perf_counter() - tic
        info["dirs"][label] = str(folder.relative_to(out))
    info["timings"] = timings
    return info
