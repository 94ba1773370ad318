"""Every setting of the service, read from the environment in one place.

Each field is read from ``HOLOSCENE_<NAME>`` (for example ``HOLOSCENE_WORKERS=2``). The app
takes its settings from :func:`get_settings` (cached); tests build a :class:`Settings` directly
and pass it to :func:`service.app.create_app`.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

#: Where the set-up step unpacks three.js and Swagger UI (``scripts/fetch_three.sh``,
#: ``scripts/fetch_swagger_ui.sh``); not committed.
DEFAULT_VENDOR_DIR = Path(__file__).resolve().parent / "static" / "vendor"


def default_data_dir() -> Path:
    """The user's data folder for the service: ``$XDG_DATA_HOME/holoscene/service``, by default
    ``~/.local/share/holoscene/service`` (never inside the checkout)."""
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "holoscene" / "service"


class Settings(BaseSettings):
    """The service's configuration. Sizes are bytes, times are seconds."""

    model_config = SettingsConfigDict(env_prefix="HOLOSCENE_", frozen=True, extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    data_dir: Path = Field(default_factory=default_data_dir,
                           description="SQLite store and job files (one server per folder)")

    workers: int = Field(default=2, ge=1, le=64, description="worker processes (CPU-bound jobs)")
    threads_per_worker: int = Field(default=1, ge=1, le=64, description="torch/BLAS threads")
    max_queue: int = Field(default=8, ge=0, description="queued jobs beyond which POST gets 503")
    job_time_limit_s: float = Field(default=300.0, gt=0, description="per-job wall-clock limit")
    max_wait_s: float = Field(default=120.0, ge=0, description="largest accepted ?wait=")
    on_restart: Literal["rerun", "fail"] = Field(
        default="rerun", description="what happens to jobs that were running when the server stopped"
    )
    max_attempts: int = Field(default=2, ge=1, description="runs of one job across restarts")

    job_ttl_s: float = Field(default=7 * 24 * 3600.0, ge=0,
                             description="finished jobs older than this are deleted (0: never)")

    max_upload_bytes: int = Field(default=25 * 1024 * 1024, gt=0, description="whole request body")
    max_pixels: int = Field(default=40_000_000, gt=0, description="decoded image width x height")
    max_json_bytes: int = Field(default=2 * 1024 * 1024, gt=0, description="detections/options")

    api_key: SecretStr | None = Field(default=None, description="if set, X-API-Key must match")
    cors_origins: list[str] = Field(default_factory=list, description="CORS off when empty")

    vendor_dir: Path = DEFAULT_VENDOR_DIR

    # The work the worker processes do, as "module:function" so that spawned processes can
    # import it. Tests point these at small real functions of their own.
    reconstruct_task: str = "service.tasks:reconstruct"
    validate_task: str = "service.tasks:validate"
    plausibility_task: str = "service.tasks:plausibility"
    warm_task: str = "service.tasks:warm"

    @property
    def db_path(self) -> Path:
        return self.data_dir / "jobs.sqlite3"

    @property
    def jobs_dir(self) -> Path:
        return self.data_dir / "jobs"


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings from the environment, read once per process."""
    return Settings()
