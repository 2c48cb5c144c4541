"""Settings of the web app and its workers: one table, read the same way by both.

Order (later wins): the defaults below, the instance config ``<data dir>/config.json``,
the environment (``LANE_<NAME>``), explicit overrides (command-line flags or a test's
mapping). Flask-free, so the worker process loads settings exactly as the web process does.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ENV_PREFIX = "LANE_"
# Heartbeat period of a worker process, s; /api/health calls it alive within 3 periods
# (here, not in web.worker, so the web process never imports huey's consumer).
WORKER_BEAT_S = 2.0
WORKER_ALIVE_S = 3 * WORKER_BEAT_S
INSTANCE_CONFIG = "config.json"

_SIZE_UNITS = {"": 1, "b": 1, "k": 1 << 10, "kb": 1000, "kib": 1 << 10, "m": 1 << 20, "mb": 1000**2,
               "mib": 1 << 20, "g": 1 << 30, "gb": 1000**3, "gib": 1 << 30}


def parse_size(value: Any) -> int:
    """Return a byte count from ``1073741824``, ``"500M"``, ``"1GiB"`` or ``"2.5 MB"``."""
    if isinstance(value, bool):
        raise ValueError("a size must be a number of bytes or like 500M / 1GiB")
    if isinstance(value, (int, float)):
        size = float(value)
    else:
        m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([a-zA-Z]*)\s*", str(value))
        if m is None or m.group(2).lower() not in _SIZE_UNITS:
            raise ValueError(f"{value!r} is not a size (examples: 1048576, 500M, 1GiB)")
        size = float(m.group(1)) * _SIZE_UNITS[m.group(2).lower()]
    if size <= 0:
        raise ValueError("a size must be positive")
    return int(size)


def _positive(kind: Callable[[Any], Any]) -> Callable[[Any], Any]:
    def parse(value: Any) -> Any:
        if isinstance(value, bool):
            raise ValueError("expected a number")
        number = kind(value)
        if number <= 0:
            raise ValueError("must be positive")
        return number
    return parse


def _non_negative(value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError("expected a number")
    number = float(value)
    if number < 0:
        raise ValueError("must be 0 or more")
    return number


def _optional_non_negative(value: Any) -> float | None:
    return None if value is None or str(value).strip() == "" else _non_negative(value)


def _port(value: Any) -> int:
    port = int(value)
    if not 0 <= port <= 65535:
        raise ValueError("must be 0..65535")
    return port


def _text(value: Any) -> str:
    return str(value).strip()


def _optional_text(value: Any) -> str | None:
    text = "" if value is None else str(value).strip()
    return text or None


def _path(value: Any) -> str:
    return str(Path(str(value)).expanduser().resolve())


@dataclass(frozen=True)
class Setting:
    name: str
    default: Any
    parse: Callable[[Any], Any]
    help: str
    flag: str | None = None  # command-line flag of app.py, None when environment-only


# Each default with its reason; the README's configuration table is this table.
SETTINGS: tuple[Setting, ...] = (
    Setting("HOST", "127.0.0.1", _text, "address to listen on (loopback: not exposed by default)", "--host"),
    Setting("PORT", 5000, _port, "TCP port of the web server", "--port"),
    Setting("DATA_DIR", "./instance", _path,
            "folder for uploads, results, the job database and the SQLite queue", "--data-dir"),
    Setting("WORKERS", 1, _positive(int),
            "worker processes; one video keeps about one core busy (plus ffmpeg)", "--workers"),
    Setting("THREADS", 16, _positive(int),
            "web server threads; an upload holds one while it streams in and is checked", "--threads"),
    Setting("MAX_UPLOADS", 8, _positive(int),
            "uploads taken at once (at most half the threads, so the API always has some); more get 503 busy"),
    Setting("MAX_UPLOAD_BYTES", 1 << 30, parse_size,
            "largest accepted upload, bytes or like 500M / 1GiB (413 above it)", "--max-upload"),
    Setting("MAX_DURATION_S", 900.0, _positive(float),
            "longest accepted video, seconds (422 above it): bounds a job's run time", "--max-duration"),
    Setting("RETENTION_HOURS", 168.0, _positive(float),
            "finished jobs and their files are deleted after this many hours", "--retention-hours"),
    Setting("API_TOKEN", None, _optional_text,
            "when set, /api requires it (Bearer header or the page's cookie); env only, so it never shows in ps"),
    Setting("QUEUE", "", _text,
            "empty: huey SqliteHuey in the data dir; redis://host:port/db: RedisHuey (many machines)", "--queue"),
    Setting("QUEUE_NAME", "lane", _text, "huey queue name (keys in Redis are prefixed with it)"),
    Setting("MAX_QUEUED", 100, _positive(int), "uploads are refused with 503 while this many jobs wait"),
    Setting("JOB_LEASE_S", 60.0, _positive(float),
            "a running job whose heartbeat is older than this is taken as orphaned (worker died)"),
    Setting("PRESET", "veryfast", _text, "default x264 preset for the annotated video"),
    Setting("PROGRESS_INTERVAL_S", 0.5, _positive(float),
            "a running job writes progress and heartbeat this often: smooth bars, few writes"),
    Setting("DATABASE_URL", "", _text,
            "empty: the job store is SQLite in the data dir; postgresql://...: PostgreSQL (many machines)",
            "--database-url"),
    Setting("SERVER_URL", "", _text,
            "a worker with no shared disk: the web app's URL, files go over HTTP (needs WORKER_TOKEN)"),
    Setting("WORKER_TOKEN", None, _optional_text,
            "secret of /internal (worker file transfer); set on the web app and its remote workers; env only"),
    Setting("SEGMENT_S", None, _optional_non_negative,
            "videos longer than this are split into segments of about this length, one task each (0: never; "
            "unset: 120 with a Redis queue or several workers, never for the embedded single worker)"),
    Setting("SEGMENT_LEAD_S", 3.0, _non_negative,
            "a segment tracks this much video before its start without writing it, so the seam has settled"),
)

BY_NAME = {s.name: s for s in SETTINGS}


def _apply(settings: dict[str, Any], source: Mapping[str, Any], where: str) -> None:
    for key, value in source.items():
        name = key.upper()
        if name not in BY_NAME:
            raise ValueError(f"unknown setting {key!r} in {where}")
        try:
            settings[name] = BY_NAME[name].parse(value) if value is not None else None
        except (TypeError, ValueError) as exc:
            raise ValueError(f"setting {name} from {where}: {exc}") from exc


def load_settings(overrides: Mapping[str, Any] | None = None,
                  environ: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Return every setting, resolved defaults -> instance config -> environment -> overrides.

    Raises ``ValueError`` naming the setting and its source when a value does not parse.
    """
    environ = os.environ if environ is None else environ
    overrides = {k.upper(): v for k, v in (overrides or {}).items() if v is not None}
    env = {k[len(ENV_PREFIX):]: v for k, v in environ.items()
           if k.startswith(ENV_PREFIX) and k[len(ENV_PREFIX):] in BY_NAME}

    settings = {s.name: s.parse(s.default) if s.default is not None else None for s in SETTINGS}
    # The data dir decides where the instance config is, so it is resolved first.
    _apply(settings, {k: v for k, v in env.items() if k == "DATA_DIR"}, "the environment")
    _apply(settings, {k: v for k, v in overrides.items() if k == "DATA_DIR"}, "the overrides")

    instance_file = Path(settings["DATA_DIR"]) / INSTANCE_CONFIG
    if instance_file.is_file():
        try:
            instance = json.loads(instance_file.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read {instance_file}: {exc}") from exc
        if not isinstance(instance, dict):
            raise ValueError(f"{instance_file} must hold a JSON object")
        # the file lives in the data dir, so it cannot move it
        instance = {k: v for k, v in instance.items() if k.upper() != "DATA_DIR"}
        _apply(settings, instance, str(instance_file))
    _apply(settings, env, "the environment")
    _apply(settings, overrides, "the overrides")
    return settings


def data_paths(settings: Mapping[str, Any]) -> dict[str, Path]:
    """Return the folders and files inside the data dir (created on first use)."""
    root = Path(settings["DATA_DIR"])
    return {
        "root": root,
        "jobs": root / "jobs",
        "tmp": root / "tmp",
        "db": root / "jobs.sqlite3",
        "queue": root / "queue.sqlite3",
    }


def ensure_data_dir(settings: Mapping[str, Any]) -> dict[str, Path]:
    paths = data_paths(settings)
    for key in ("root", "jobs", "tmp"):
        paths[key].mkdir(parents=True, exist_ok=True)
    return paths
