"""`--help` texts are plain text: bracketed words (TOML sections, extras, stated defaults) are
printed, not swallowed as markup."""

from __future__ import annotations

from typer.testing import CliRunner

from rtnav.cli.main import app


def test_eval_help_keeps_bracketed_words():
    res = CliRunner().invoke(app, ["eval", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    text = " ".join(res.output.split())
    for words in ("[go2] settings", "[distributed] extra", "[default: 16]", "[default: office]"):
        assert words in text, words


def test_reliability_train_help_keeps_bracketed_words():
    res = CliRunner().invoke(app, ["reliability", "train", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    assert "[mlp]" in " ".join(res.output.split())
