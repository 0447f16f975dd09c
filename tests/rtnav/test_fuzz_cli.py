"""Fuzz tests of the command line, in process (click's CliRunner): random, mutated and
truncated settings files (`rtnav eval --config`), VLN-CE episode files (`--episodes-file`) and
CARMEN logs (`rtnav logs info`) end in a one-line error with exit code 2, or get past the
reader; never a traceback. Under `pytest -m slow`: many more examples, and a real run whose
batch file or manifest is damaged before `--resume` (intact batches survive byte for byte).

So that a valid input does not start an evaluation, the eval command is stopped by a sentinel
right after the reader under test (settings: where --out is checked; episodes: after
episodes_from_file returns).
"""

from __future__ import annotations

import gzip
import json
import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from rtnav.cli.main import app
from tests.rtnav.fuzz_inputs import FAST, SLOW, damaged, mutated_json
from tests.rtnav.test_fuzz_readers import CARMEN_GZ, CARMEN_PLAIN, VLNCE_DOC, VLNCE_TEXT


class _Reached(Exception):
    """The sentinel: the input under test was accepted."""


def one_line_error(res) -> str:
    """The error line of a result that must be a one-line exit-2 error (no traceback)."""
    assert not isinstance(res.exception, _Reached)
    assert res.exit_code == 2, (res.exit_code, res.output, repr(res.exception))
    assert isinstance(res.exception, SystemExit), repr(res.exception)
    lines = res.stderr.strip().splitlines()
    errors = [ln for ln in lines if ln.startswith("rtnav: error: ")]
    # One error line, the last; lines before it may only be the command's own progress notes.
    assert len(errors) == 1 and lines[-1] == errors[0], res.stderr
    assert "Traceback" not in res.output
    return errors[0]


def accepted_or_one_line_error(res) -> bool:
    """True when the input got past the reader; else it must be a one-line exit-2 error."""
    if isinstance(res.exception, _Reached):
        return True
    one_line_error(res)
    return False


# ---------------------------------------------------------------------------- settings files


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # JSON's escapes are TOML basic-string escapes
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        inner = ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()
                          if x is not None)  # fmt: skip
        return "{" + inner + "}"
    raise TypeError(type(v))


def to_toml(doc: dict, prefix: str = "") -> str:
    """TOML text of a settings dict (None values left out, as TOML has no null)."""
    lines = [f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in doc.items()
             if v is not None and not isinstance(v, dict)]  # fmt: skip
    out = "\n".join(lines) + ("\n" if lines else "")
    for k, v in doc.items():
        if isinstance(v, dict):
            name = f"{prefix}.{json.dumps(str(k))}" if prefix else json.dumps(str(k))
            out += f"\n[{name}]\n" + to_toml(v, name)
    return out


def _settings_doc() -> dict:
    from rtnav.settings import EvalSettings

    return EvalSettings().to_dict()


SETTINGS_DOC = _settings_doc()
SETTINGS_TEXT = to_toml(SETTINGS_DOC).encode()

TOML_INPUTS = st.one_of(
    mutated_json(SETTINGS_DOC).map(lambda d: to_toml(d).encode() if isinstance(d, dict) else b""),
    damaged(SETTINGS_TEXT),
    st.integers(0, len(SETTINGS_TEXT)).map(lambda k: SETTINGS_TEXT[:k]),
    st.text(max_size=80).map(str.encode),
    st.binary(max_size=80),
)


@pytest.fixture()
def stop_after_settings(monkeypatch):
    import rtnav.cli.eval_cmd as eval_cmd

    def reached(*args, **kwargs):
        raise _Reached

    monkeypatch.setattr(eval_cmd, "check_out", reached)


def check_settings_file(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "settings.toml"
        path.write_bytes(data)
        out = Path(tmp) / "run"
        res = CliRunner().invoke(app, ["eval", "--config", str(path), "--out", str(out)])
        accepted_or_one_line_error(res)
        assert not out.exists()  # nothing is written before the settings validate


def test_the_unmutated_settings_file_is_accepted(stop_after_settings):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "settings.toml"
        path.write_bytes(SETTINGS_TEXT)
        res = CliRunner().invoke(app, ["eval", "--config", str(path)])
    assert isinstance(res.exception, _Reached), res.output


def test_a_wrong_type_names_its_key(stop_after_settings):
    doc = json.loads(json.dumps(SETTINGS_DOC))
    doc["runner"]["batch_episodes"] = "four"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "settings.toml"
        path.write_text(to_toml(doc))
        line = one_line_error(CliRunner().invoke(app, ["eval", "--config", str(path)]))
    assert "batch_episodes" in line


def test_a_list_element_of_another_type_names_its_key(stop_after_settings):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "settings.toml"
        path.write_text('configurations = [true, "online"]\n')
        line = one_line_error(CliRunner().invoke(app, ["eval", "--config", str(path)]))
    assert "configurations[0]" in line and "True" in line


def test_a_settings_file_that_is_not_utf8_names_the_file(stop_after_settings):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "settings.toml"
        path.write_bytes(b'family = "\xff"\n')
        line = one_line_error(CliRunner().invoke(app, ["eval", "--config", str(path)]))
    assert str(path) in line and "UTF-8" in line


@settings(FAST, max_examples=60)
@given(TOML_INPUTS)
def test_settings_files_fast(stop_after_settings, data):
    check_settings_file(data)


@pytest.mark.slow
@settings(SLOW, max_examples=1500)
@given(TOML_INPUTS)
def test_settings_files_slow(stop_after_settings, data):
    check_settings_file(data)


# ---------------------------------------------------------------------------- episode files


@pytest.fixture()
def stop_after_episodes(monkeypatch):
    import rtnav.evaluation.episode_pool as episode_pool

    real = episode_pool.episodes_from_file

    def read_then_stop(*args, **kwargs):
        real(*args, **kwargs)
        raise _Reached

    monkeypatch.setattr(episode_pool, "episodes_from_file", read_then_stop)


def check_episode_file(data: bytes, gz: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / ("episodes.json.gz" if gz else "episodes.json")
        path.write_bytes(data)
        out = Path(tmp) / "run"
        args = ["eval", "--episodes-file", str(path), "--reliability", "heuristic"]
        res = CliRunner().invoke(app, [*args, "--out", str(out)])
        if not accepted_or_one_line_error(res):
            assert str(path) in res.stderr  # the error names the file
        assert not out.exists()


EPISODE_INPUTS = st.one_of(
    mutated_json(VLNCE_DOC).map(lambda d: (json.dumps(d).encode(), False)),
    damaged(VLNCE_TEXT).map(lambda b: (b, False)),
    mutated_json(VLNCE_DOC).map(lambda d: (gzip.compress(json.dumps(d).encode()), True)),
    damaged(gzip.compress(VLNCE_TEXT)).map(lambda b: (b, True)),
)


def test_the_unmutated_episode_file_is_accepted(stop_after_episodes):
    check_episode_file(VLNCE_TEXT, False)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "episodes.json"
        path.write_bytes(VLNCE_TEXT)
        res = CliRunner().invoke(
            app, ["eval", "--episodes-file", str(path), "--reliability", "heuristic"]
        )
    assert isinstance(res.exception, _Reached), res.output


@settings(FAST, max_examples=40)
@given(EPISODE_INPUTS)
def test_episode_files_fast(stop_after_episodes, case):
    check_episode_file(*case)


@pytest.mark.slow
@settings(SLOW, max_examples=800)
@given(EPISODE_INPUTS)
def test_episode_files_slow(stop_after_episodes, case):
    check_episode_file(*case)


# ---------------------------------------------------------------------------- CARMEN logs


def check_log_info(data: bytes, gz: bool) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / ("l.log.gz" if gz else "l.log")
        path.write_bytes(data)
        res = CliRunner().invoke(app, ["logs", "info", str(path)])
        if res.exit_code == 0:
            assert res.exception is None and "scans x" in res.stdout
            warnings = res.stderr.splitlines()
            assert len(warnings) <= 1 and all(w.startswith("rtnav: warning: ") for w in warnings)
        else:
            assert str(path) in one_line_error(res)


LOG_INPUTS = st.booleans().flatmap(
    lambda gz: st.tuples(damaged(CARMEN_GZ if gz else CARMEN_PLAIN), st.just(gz))
)


@settings(FAST, max_examples=40)
@given(LOG_INPUTS)
def test_log_info_fast(case):
    check_log_info(*case)


@pytest.mark.slow
@settings(SLOW, max_examples=800)
@given(LOG_INPUTS)
def test_log_info_slow(case):
    check_log_info(*case)


# ---------------------------------------------------------------------------- --resume


def _files_of(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*.parquet"))}


@pytest.mark.slow
def test_resume_recovers_a_damaged_batch_and_refuses_a_damaged_manifest(tmp_path):
    """A real two-batch run; one batch file damaged: --resume keeps the other batch's files
    byte for byte and reruns the damaged one to the same tables; a damaged manifest: a
    one-line error and nothing changed."""
    from rtnav.evaluation.results import RunDir

    out = tmp_path / "run"
    args = ["eval", "--episodes", "2", "--batch-episodes", "1", "--configs", "language_only",
            "--out", str(out)]  # fmt: skip
    first = CliRunner().invoke(app, args)
    assert first.exit_code == 0, first.output
    ref = RunDir.open(out)
    ref_steps, files = ref.step_table(), ref.files()
    clean = _files_of(out)
    damaged_file = out / "steps" / files[1]
    damaged_file.write_bytes(damaged_file.read_bytes()[:-40])
    res = CliRunner().invoke(app, [*args, "--resume"])
    assert res.exit_code == 0, res.output
    assert "Traceback" not in res.output
    after = _files_of(out)
    for rel in (f"episodes/{files[0]}", f"steps/{files[0]}"):
        assert after[rel] == clean[rel]
    again = RunDir.open(out)
    assert again.clean() == {0, 1}
    got = again.step_table()
    assert set(got) == set(ref_steps)
    for k in ref_steps:
        assert (got[k] == ref_steps[k]).all() or (
            got[k].dtype.kind == "f" and ((got[k] == ref_steps[k]) | (got[k] != got[k])).all()
        ), k
    manifest = out / "manifest.json"
    manifest.write_text(manifest.read_text()[:25])
    snap = {**_files_of(out), "manifest.json": manifest.read_bytes()}
    one_line_error(CliRunner().invoke(app, [*args, "--resume"]))
    assert {**_files_of(out), "manifest.json": manifest.read_bytes()} == snap
