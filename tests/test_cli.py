"""The command line's own behaviour: its help, its last line on a physics report, its progress
bar beside log records, and the file mode of the JSON it writes."""

from __future__ import annotations

import logging
import os

import pytest

from holoscene.cli import build_parser, check_summary
from holoscene.console import BarAwareHandler, ProgressBar, StderrLine
from holoscene.export import write_json_atomic


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--help"])
    out = capsys.readouterr().out
    for command in ("warmup", "detect", "fit-body", "reconstruct", "serve"):
        assert command in out.split("positional arguments")[0], command  # the description


def test_an_implausible_scene_is_named_by_its_first_reason():
    report = {"plausible": False, "max_penetration_mm": 4.5,
              "reasons": ["body not balanced: centre of mass 6.1 cm outside its support",
                          "object:0_chair tips over"]}
    line = check_summary(report)
    assert line.startswith("physics check: implausible: body not balanced")
    assert "1 more reason(s)" in line and "4.5 mm" in line
    assert check_summary({**report, "plausible": True, "reasons": []}) == (
        "physics check: plausible (max penetration 4.5 mm)")
    assert "no reason given" in check_summary({**report, "reasons": []})


def test_a_log_record_starts_a_line_of_its_own(capsys):
    line = StderrLine()
    bar = ProgressBar(width=10, line=line)
    logger = logging.getLogger("holoscene.test_cli")
    handler = BarAwareHandler(line)
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    logger.addHandler(handler)
    logger.propagate = False
    try:
        bar("stage1_body", 0.5)
        logger.warning("a record mid-bar")
        bar("physics check", 0.92)
        bar("done", 1.0)
        logger.warning("a record after the bar")
    finally:
        logger.removeHandler(handler)
        logger.propagate = True
    text = capsys.readouterr().err
    lines = text.split("\n")
    records = [n for n, row in enumerate(lines) if "WARNING" in row]
    assert len(records) == 2
    for n in records:  # the record is the whole line, not the tail of a bar's
        assert lines[n].startswith("WARNING holoscene.test_cli: a record")
    assert "[#####-----]" in lines[records[0] - 1]  # the bar's line was ended first
    assert text.endswith("a record after the bar\n")


def test_json_gets_the_mode_of_any_new_file(tmp_path):
    old = os.umask(0o022)
    try:
        write_json_atomic(tmp_path / "result.json", {"a": 1})
        (tmp_path / "plain.json").write_text("{}")
    finally:
        os.umask(old)
    assert (tmp_path / "result.json").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "plain.json").stat().st_mode & 0o777 == 0o644
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp left
