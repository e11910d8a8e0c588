"""Text from users prints literally: file names, values and hints with brackets are never read
as rich markup (``bad[red].yaml`` keeps its name, ``[1]`` and ``'microbot[ray]'`` survive)."""

from __future__ import annotations

import io

import yaml
from rich.console import Console
from typer.testing import CliRunner

from microbot import common
from microbot.main import app

runner = CliRunner()


def test_a_bracketed_file_name_and_value_survive(tmp_path):
    scene = tmp_path / "bad[red].yaml"
    scene.write_text(yaml.safe_dump({"vessel": {"kind": "straight", "radius": 12,
                                                "length": 50}, "rbc": {"scale": [1]}}))
    r = runner.invoke(app, ["scene", "--vessel", str(scene)])
    assert r.exit_code == 2
    assert "bad[red].yaml" in r.stderr
    assert "got [1]" in r.stderr


def test_a_missing_bracketed_path_is_named_exactly(tmp_path):
    missing = tmp_path / "x[bold]y[/].yaml"
    r = runner.invoke(app, ["plan", "--vessel", str(missing), "--controller", "greedy"])
    assert r.exit_code == 2
    assert str(missing) in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_hints_with_brackets_print_as_written(monkeypatch):
    buffer = io.StringIO()
    monkeypatch.setattr(common, "err", Console(file=buffer, markup=False, highlight=False,
                                               width=200))
    common.report_error("Ray is not installed: pip install 'microbot[ray]'")
    assert buffer.getvalue() == "error: Ray is not installed: pip install 'microbot[ray]'\n"


def test_the_consoles_never_read_markup():
    for console in (common.err, common.out):
        assert console.render_str("[bold]x[/] [ray]").plain == "[bold]x[/] [ray]"
