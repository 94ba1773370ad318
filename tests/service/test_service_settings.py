"""The service's settings: the data folder lies in the user's data folder, never in the checkout,
and the environment overrides it."""

from __future__ import annotations

from pathlib import Path

from service.settings import Settings

ROOT = Path(__file__).resolve().parents[2]


def test_default_data_dir_is_the_users_data_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("HOLOSCENE_DATA_DIR", raising=False)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert Settings().data_dir == tmp_path / "xdg" / "holoscene" / "service"
    monkeypatch.delenv("XDG_DATA_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    default = Settings().data_dir
    assert default == tmp_path / "home" / ".local" / "share" / "holoscene" / "service"
    assert ROOT not in default.resolve().parents


def test_the_environment_overrides_the_data_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("HOLOSCENE_DATA_DIR", str(tmp_path / "mine"))
    assert Settings().data_dir == tmp_path / "mine"
