"""The results file of a sweep: one SQLite database, one row per finished episode.

Why SQLite: it ships with Python (no dependency), every insert is an atomic transaction
that survives a killed process or a power cut (the write-ahead log is replayed on the next
open), a primary key on (config hash, episode key) makes "none counted twice" a database
constraint, and rows can be appended one at a time as episodes finish, which Parquet
files cannot do without rewriting. Only the sweep's main process writes; workers return
their records to it.

Tables
------
``config(hash, json)``: the validated experiment configuration each hash stands for.
``episodes(config_hash, key, kind, scene, method, seed, status, error, record, blob,
wall_time)``: ``status`` is ``"ok"`` or ``"error"`` (with the exception in ``error``);
``record`` is the episode's JSON result, ``blob`` optional binary data (a flow map).
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

from crowdmap.errors import InputError, file_error

_SCHEMA = """
CREATE TABLE IF NOT EXISTS config (hash TEXT PRIMARY KEY, json TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS episodes (
    config_hash TEXT NOT NULL,
    key TEXT NOT NULL,
    kind TEXT NOT NULL,
    scene TEXT NOT NULL,
    method TEXT NOT NULL,
    seed INTEGER NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('ok', 'error')),
    error TEXT,
    record TEXT,
    blob BLOB,
    wall_time REAL NOT NULL,
    PRIMARY KEY (config_hash, key)
);
"""


@dataclass(frozen=True)
class StoredEpisode:
    """One row of the ``episodes`` table (``record`` decoded)."""

    key: str
    kind: str
    scene: str
    method: str
    seed: int
    status: str
    error: str | None
    record: dict[str, Any]
    blob: bytes | None
    wall_time: float


class ResultStore:
    """The results file of one experiment configuration.

    Parameters
    ----------
    path
        The SQLite file (created if missing).
    config_hash, config_json
        The sweep's configuration. A file holding another configuration is refused
        unless `force`, which empties it first.
    force
        Replace results of a different configuration.
    """

    def __init__(
        self,
        path: str | PathLike[str],
        config_hash: str,
        config_json: str,
        force: bool = False,
    ) -> None:
        self.path = Path(path)
        self.config_hash = config_hash
        try:
            self._db = sqlite3.connect(self.path)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(_SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise file_error(self.path, None, f"not a crowdmap results file ({exc})") from None
        others = [
            (h, j) for h, j in self._db.execute("SELECT hash, json FROM config") if h != config_hash
        ]
        if others and not force:
            raise file_error(
                self.path,
                None,
                "holds results of a different configuration ("
                + _difference(json.loads(others[0][1]), json.loads(config_json))
                + "); use another --out, the same settings, or --force to replace them",
            )
        with self._db:
            if others:
                self._db.execute("DELETE FROM episodes WHERE config_hash != ?", (config_hash,))
                self._db.execute("DELETE FROM config WHERE hash != ?", (config_hash,))
            self._db.execute(
                "INSERT OR IGNORE INTO config (hash, json) VALUES (?, ?)",
                (config_hash, config_json),
            )

    def done(self) -> set[str]:
        """Keys of the episodes recorded as ok (a resumed sweep retries failed ones)."""
        rows = self._db.execute(
            "SELECT key FROM episodes WHERE config_hash = ? AND status = 'ok'",
            (self.config_hash,),
        )
        return {k for (k,) in rows}

    def add(
        self,
        key: str,
        kind: str,
        scene: str,
        method: str,
        seed: int,
        status: str,
        record: dict[str, Any] | None,
        error: str | None = None,
        blob: bytes | None = None,
        wall_time: float = 0.0,
    ) -> None:
        """Record one finished episode (committed before returning), replacing an earlier
        failure of it. Recording an ok episode twice is an error: a resumed sweep must
        skip finished episodes."""
        try:
            with self._db:
                self._db.execute(
                    "DELETE FROM episodes WHERE config_hash = ? AND key = ? AND status = 'error'",
                    (self.config_hash, key),
                )
                self._db.execute(
                    "INSERT INTO episodes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        self.config_hash,
                        key,
                        kind,
                        scene,
                        method,
                        int(seed),
                        status,
                        error,
                        None if record is None else json.dumps(record),
                        blob,
                        float(wall_time),
                    ),
                )
        except sqlite3.IntegrityError:
            raise InputError(f"{self.path}: episode {key!r} is already recorded") from None

    def episodes(self, kind: str | None = None) -> list[StoredEpisode]:
        """Recorded episodes, optionally of one kind, ordered by key."""
        return _episodes(self._db, self.config_hash, kind)

    def close(self) -> None:
        """Close the database."""
        self._db.close()


def read_episodes(path: str | PathLike[str], kind: str | None = None) -> list[StoredEpisode]:
    """The episodes of a results file, opened read-only (the file is not changed), as
    `ResultStore.episodes` gives them; for comparing two sweeps.

    Raises
    ------
    InputError
        If `path` is missing or not a crowdmap results file of one configuration.
    """
    path = Path(path)
    if not path.is_file():
        raise file_error(
            path, None, "no such results file (a crowdmap reproduce --out DIR's results.sqlite)"
        )
    try:
        db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
        try:
            hashes = [h for (h,) in db.execute("SELECT hash FROM config")]
            if len(hashes) != 1:
                raise file_error(path, None, f"expected one configuration, found {len(hashes)}")
            return _episodes(db, hashes[0], kind)
        finally:
            db.close()
    except sqlite3.DatabaseError as exc:
        raise file_error(path, None, f"not a crowdmap results file ({exc})") from None


def _episodes(db: sqlite3.Connection, config_hash: str, kind: str | None) -> list[StoredEpisode]:
    """The episodes of `config_hash` in `db`, optionally of one kind, ordered by key."""
    query = (
        "SELECT key, kind, scene, method, seed, status, error, record, blob, wall_time "
        "FROM episodes WHERE config_hash = ?"
    )
    args: tuple[object, ...] = (config_hash,)
    if kind is not None:
        query += " AND kind = ?"
        args += (kind,)
    rows = db.execute(query + " ORDER BY key", args)
    return [
        StoredEpisode(k, kd, sc, m, s, st, e, json.loads(r) if r else {}, b, w)
        for k, kd, sc, m, s, st, e, r, b, w in rows
    ]


def _difference(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> str:
    """The first setting that differs, as ``name: old -> new``."""
    for key in sorted(set(old) | set(new)):
        a, b = old.get(key), new.get(key)
        if a != b:
            if isinstance(a, dict) and isinstance(b, dict):
                return _difference(a, b, f"{prefix}{key}.")
            return f"{prefix}{key}: {a!r} -> {b!r}"
    return "same settings, different version"
