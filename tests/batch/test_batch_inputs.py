"""Batch inputs, result folders, summary and resume plan, without Ray (fast)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from holoscene.batch import (
    BatchConfig,
    BatchError,
    BatchInput,
    BatchProgress,
    discover_inputs,
    plan_batch,
    progress_line,
    read_summary,
    run_input,
)
from holoscene.batch.results import MARKER, Outcome, SummaryWriter, error_info
from holoscene.cli import main
from holoscene.errors import FitError, InputError


def _touch(path: Path, text: str = "{}") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_a_folder_pairs_an_image_and_detections_by_stem(tmp_path):
    for name in ("a.json", "a.JPG", "b.png", "c.json", ".hidden.json", "notes.txt"):
        _touch(tmp_path / name)
    (tmp_path / "sub").mkdir()
    _touch(tmp_path / "sub" / "d.json")
    found = discover_inputs([tmp_path])
    assert [i.id for i in found] == ["a", "b", "c"]
    a, b, c = found
    assert (a.detections.name, a.image.name) == ("a.json", "a.JPG")
    assert (b.detections, b.image.name) == (None, "b.png")
    assert (c.detections.name, c.image) == ("c.json", None)
    assert all(i.problem is None for i in found)


def test_a_manifest_resolves_paths_against_its_folder_and_keeps_bad_lines_as_failures(tmp_path):
    lines = [
        {"id": "x1", "detections": "det/x1.json", "options": {"stage2": False}},
        {"image": "rgb/frame7.jpg"},                       # id from the image's stem
        "# a comment",
        "",
        "{not json",
        {"id": "../up", "detections": "y.json"},
        {"id": "z", "detections": "z.json", "colour": "red"},
        {"id": "nothing"},
    ]
    text = "\n".join(line if isinstance(line, str) else json.dumps(line) for line in lines)
    manifest = _touch(tmp_path / "lists" / "run.jsonl", text)
    found = discover_inputs([manifest])
    assert [i.id for i in found] == ["x1", "frame7", "run-line5", "run-line6", "z", "nothing"]
    x1, frame7, bad_json, bad_id, unknown, empty = found
    assert x1.detections == tmp_path / "lists" / "det" / "x1.json" and x1.options == {"stage2": False}
    assert frame7.image == tmp_path / "lists" / "rgb" / "frame7.jpg" and frame7.detections is None
    assert bad_json.problem[0] == "manifest" and f"{manifest}:5: not valid JSON" in bad_json.problem[1]
    assert bad_id.problem[0] == "id" and "'../up' is not a folder name" in bad_id.problem[1]
    assert unknown.problem[0] == "manifest.colour"
    assert empty.problem == ("detections", f"{manifest}:8: give detections, image, or both")
    assert BatchConfig(check=False).input_options(x1) == {"check": False, "stage2": False}


def test_duplicate_ids_and_empty_or_missing_sources_end_the_run_before_it_starts(tmp_path):
    _touch(tmp_path / "one" / "a.json")
    _touch(tmp_path / "two" / "a.json")
    with pytest.raises(BatchError, match="two inputs with the id 'a'"):
        discover_inputs([tmp_path / "one", tmp_path / "two"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(BatchError, match="no inputs in"):
        discover_inputs([tmp_path / "empty"])
    with pytest.raises(BatchError, match="no such folder or manifest"):
        discover_inputs([tmp_path / "missing"])


def test_a_bad_input_fails_with_the_text_the_cli_prints(tmp_path, capsys):
    bad = _touch(tmp_path / "in" / "bad.json", '{"people": [')
    out = tmp_path / "out"
    outcome = run_input(BatchInput("bad", bad, None), out, BatchConfig())
    assert main(["reconstruct", "--detections", str(bad), "--out", str(tmp_path / "cli")]) == 2
    cli_line = capsys.readouterr().err.strip().splitlines()[-1]
    assert outcome.status == "failed" and outcome.plausible is None
    assert outcome.error.code == "invalid_input" and outcome.error.field == "detections"
    assert cli_line == f"error: {outcome.error.message}"
    assert "is not valid JSON: Expecting value: line 1 column 13" in outcome.error.message
    missing = run_input(BatchInput("gone", None, tmp_path / "gone.png"), out, BatchConfig())
    assert missing.error.message == f"image: cannot read {tmp_path / 'gone.png'}: No such file or directory"
    unknown = run_input(BatchInput("opt", _touch(tmp_path / "in" / "ok.json"), None, {"speed": 3}), out, BatchConfig())
    assert (unknown.error.field, unknown.error.code) == ("options.speed", "invalid_input")
    assert not (out / "bad").exists() and not list(out.glob(".partial/*"))


def test_error_codes_follow_the_service_mapping():
    assert error_info(InputError("people[0]", "bad")).code == "invalid_input"
    assert error_info(FitError("diverged")) == error_info(FitError("diverged"))
    assert error_info(FitError("diverged")).code == "fit_failed"
    assert error_info(KeyError("x")).message == "KeyError: 'x'"


def _complete(out: Path, ident: str, seconds: float = 3.5) -> None:
    folder = out / ident
    _touch(folder / "result.json")
    _touch(folder / MARKER, json.dumps({"id": ident, "seconds": seconds, "plausible": True,
                                        "files": ["result.json"]}))


def test_the_plan_skips_complete_folders_and_failed_lines_unless_retrying(tmp_path):
    inputs = [BatchInput(n, tmp_path / f"{n}.json", None) for n in ("done", "failed", "new", "broken", "cut")]
    out = tmp_path / "out"
    _complete(out, "done")
    _complete(out, "cut", 7.25)                    # renamed, then the run died before its line
    _touch(out / "broken" / "result.json")          # no batch.json: never complete
    writer = SummaryWriter(out)
    writer.write(Outcome("done", "done", None, 3.5, True))
    writer.write(Outcome("failed", "failed", error_info(InputError("detections", "x")), 0.1, None))
    writer.write(Outcome("broken", "done", None, 1.0, None))
    writer.close()
    with (out / "summary.jsonl").open("a") as f:
        f.write('{"id": "new", "sta')                 # a line cut short
    plan = plan_batch(inputs, out, retry_failed=False)
    assert [i.id for i in plan.todo] == ["new", "broken"]
    assert plan.complete == ("done", "cut") and plan.kept_failed == ("failed",)
    assert plan.unlisted == (Outcome("cut", "done", None, 7.25, True),)
    assert [i.id for i in plan_batch(inputs, out, retry_failed=True).todo] == ["failed", "new", "broken"]
    SummaryWriter(out).close()                        # the cut line is ended, not continued
    assert read_summary(out)["failed"]["error"] == {"code": "invalid_input", "message": "detections: x",
                                                    "field": "detections"}
    assert (out / "summary.jsonl").read_text().endswith('"sta\n')


def test_the_progress_line_counts_and_rate():
    p = BatchProgress(total=40, skipped=2, done=9, failed=1, running=2, elapsed_s=120.0)
    assert p.per_minute == 5.0
    line = progress_line(p)
    assert line.startswith("[######--------------] 12/40 done 9, failed 1, running 2, skipped 2")
    assert line.endswith("| 5.0/min, 6 min left")
    assert progress_line(BatchProgress(4, 0, 3, 0, 1, 60.0)).endswith("3.0/min, 20 s left")
    assert progress_line(BatchProgress(4, 4, 0, 0, 0, 0.0)).endswith("0.0/min")
