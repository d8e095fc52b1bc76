"""Run a sweep's episodes in parallel and append each result to the results file.

Backends: ``local`` (a pool of worker processes, the default) and ``ray`` (Ray tasks on
the cluster at ``RAY_ADDRESS``, or on a local Ray instance with ``workers`` CPUs). Both
call the same `crowdmap.experiments.sweep.run_episode`, so the same configuration gives
the same records on either.

The sweep resumes: episodes already in the results file are skipped, and every finished
episode is committed as it arrives, so an interrupted sweep (Ctrl-C, a killed worker, a
killed machine) loses at most the episodes that were running. An exception inside an
episode is recorded (status ``error``) and the sweep goes on.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from crowdmap.errors import InputError
from crowdmap.experiments.store import ResultStore
from crowdmap.experiments.sweep import (
    Episode,
    ReproduceConfig,
    map_for,
    map_from_bytes,
    run_episode,
)

BACKENDS = ("local", "ray")

#: What a worker sends back: key, status, record, error, blob, wall time.
Outcome = tuple[str, str, dict[str, Any] | None, str | None, bytes | None, float]


class SweepInterrupted(InputError):
    """The sweep stopped before the end; what finished is saved."""


def work(config: ReproduceConfig, episode: Episode, flow_map: bytes | None) -> Outcome:
    """Run one episode in a worker; exceptions become an ``error`` outcome."""
    start = time.perf_counter()
    try:
        fm = map_from_bytes(flow_map) if flow_map is not None else None
        record, blob = run_episode(config, episode, fm)
        return episode.key, "ok", record, None, blob, time.perf_counter() - start
    except Exception as exc:
        tb = traceback.format_exception(exc, limit=-3)
        message = f"{type(exc).__name__}: {exc}\n" + "".join(tb[-3:])
        return episode.key, "error", None, message, None, time.perf_counter() - start


def _single_threaded() -> None:
    # Workers run side by side: one Rayon thread each avoids oversubscribing the cores.
    os.environ.setdefault("RAYON_NUM_THREADS", "1")


@dataclass
class _Job:
    episode: Episode
    flow_map: bytes | None


class _Local:
    """A pool of spawned worker processes, kept for the whole sweep."""

    def __init__(self, workers: int) -> None:
        ctx = multiprocessing.get_context("spawn")  # fork is unsafe with the core's threads
        self.pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=ctx, initializer=_single_threaded
        )

    def run(self, jobs: list[_Job], config: ReproduceConfig) -> Iterator[Outcome]:
        try:
            pending = {self.pool.submit(work, config, j.episode, j.flow_map) for j in jobs}
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in finished:
                    yield f.result()
        except BrokenProcessPool:
            raise SweepInterrupted(
                "a worker process died (killed or out of memory); finished episodes are "
                "saved, run the same command again to resume"
            ) from None

    def close(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)


class _Ray:
    """Ray tasks on the cluster at ``RAY_ADDRESS``, or on a local instance started (and
    stopped) here with `workers` CPUs."""

    def __init__(self, workers: int) -> None:
        try:
            import ray
        except ImportError:
            raise InputError(
                "--backend ray needs Ray, which is not installed: pip install 'crowdmap[ray]'"
            ) from None
        self.ray = ray
        self.started = not ray.is_initialized()
        if self.started:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            address = os.environ.get("RAY_ADDRESS")
            if address:
                ray.init(address=address, **kwargs)
            else:
                # Workers of a local instance inherit this environment (a runtime_env would
                # do the same on a cluster, but its setup cost tens of seconds per worker).
                _single_threaded()
                ray.init(num_cpus=workers, **kwargs)
        self.remote = ray.remote(work)

    def run(self, jobs: list[_Job], config: ReproduceConfig) -> Iterator[Outcome]:
        ray = self.ray
        config_ref = ray.put(config)
        pending = [self.remote.remote(config_ref, j.episode, j.flow_map) for j in jobs]
        while pending:
            finished, pending = ray.wait(pending, num_returns=1)
            for ref in finished:
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    raise SweepInterrupted(
                        f"a Ray worker failed ({type(exc).__name__}); finished episodes are "
                        "saved, run the same command again to resume"
                    ) from None
                yield outcome

    def close(self) -> None:
        if self.started:
            self.ray.shutdown()


def run_sweep(
    config: ReproduceConfig,
    out: Path,
    backend: str = "local",
    workers: int | None = None,
    force: bool = False,
    progress: Callable[[str], None] | None = None,
) -> ResultStore:
    """Run (or resume) every episode of `config`; results go to ``out/results.sqlite``.

    Parameters
    ----------
    config
        The sweep.
    out
        Output folder (created).
    backend
        ``"local"`` or ``"ray"``.
    workers
        Parallel episodes (default: the number of CPUs).
    force
        Replace a results file of a different configuration.
    progress
        Called with a status line now and then when not on a terminal (a bar is shown on
        one); None prints nothing.

    Returns
    -------
    ResultStore
        The open results file.
    """
    if backend not in BACKENDS:
        raise InputError(f"--backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    n = (os.cpu_count() or 1) if workers is None else workers
    if n < 1:
        raise InputError(f"--workers: expected at least 1, got {workers}")
    out.mkdir(parents=True, exist_ok=True)
    store = ResultStore(out / "results.sqlite", config.hash, config.to_json(), force=force)
    done = store.done()
    episodes = [e for e in config.episodes() if e.key not in done]
    by_key = {e.key: e for e in episodes}
    bar = _Progress(
        len(config.episodes()), len(done), Counter(e.kind for e in episodes), n, progress
    )
    runner = (_Local if backend == "local" else _Ray)(n) if episodes else None
    try:
        for stage in (("mapping",), ("localization", "navigation", "replay")):
            todo = [e for e in episodes if e.kind in stage]
            if not todo:
                continue
            maps = {
                (e.scene, e.method, e.seed): e.blob
                for e in store.episodes("mapping")
                if e.status == "ok" and e.blob is not None
            }
            jobs, orphans = [], []
            for e in todo:
                if e.kind in ("localization", "navigation") and map_for(config, e) not in maps:
                    orphans.append(e)
                else:
                    jobs.append(_Job(e, maps.get(map_for(config, e))))
            for e in orphans:
                store.add(
                    e.key,
                    e.kind,
                    e.scene,
                    e.method,
                    e.seed,
                    "error",
                    None,
                    error="no flow map: the mapping episode "
                    f"{'/'.join(str(p) for p in map_for(config, e) if p != '')} failed",
                )
                bar.update(e.kind, ok=False)
            assert runner is not None
            for key, status, record, error, blob, wall in runner.run(jobs, config):
                e = by_key[key]
                store.add(key, e.kind, e.scene, e.method, e.seed, status, record, error, blob, wall)
                bar.update(e.kind, ok=status == "ok", wall=wall)
    except KeyboardInterrupt:
        raise SweepInterrupted(
            "interrupted; finished episodes are saved, run the same command again to resume"
        ) from None
    finally:
        bar.close()
        if runner is not None:
            runner.close()
    return store


class _Progress:
    """One bar on a terminal; otherwise a status line every 30 s (and at the end).

    The time left is estimated per kind of episode, since a mapping episode takes minutes
    and a navigation run seconds: each kind's remaining episodes times its mean wall time
    so far, divided by the workers. While a kind still to come has not been timed, the line
    names it instead of guessing.
    """

    def __init__(
        self,
        total: int,
        done: int,
        pending: Counter[str],
        workers: int,
        lines: Callable[[str], None] | None,
    ) -> None:
        self.total, self.done, self.workers, self.lines = total, done, workers, lines
        self.pending = Counter(pending)  # kind -> episodes not yet finished
        self.counts: Counter[str] = Counter()
        self.walls: dict[str, float] = {}  # kind -> wall seconds of its timed episodes
        self.timed: Counter[str] = Counter()
        self.errors = 0
        self.start = time.monotonic()
        self.last = self.start
        self.fresh = 0
        tty = lines is not None and sys.stderr.isatty()
        self.bar = (
            tqdm(
                total=total,
                initial=done,
                desc="reproduce",
                unit="episode",
                # tqdm's own estimate assumes episodes of one length; ours is in the postfix
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]",
            )
            if tty
            else None
        )

    def _status(self) -> str:
        parts = ", ".join(f"{k} {v}" for k, v in sorted(self.counts.items()))
        return f"{parts}, errors {self.errors}" if parts else f"errors {self.errors}"

    def eta(self) -> tuple[float, list[str]]:
        """Seconds left for the kinds already timed, and the kinds still to come that are
        not (their time is not in the estimate)."""
        untimed = sorted(k for k, n in self.pending.items() if n and not self.timed[k])
        left = sum(
            n * self.walls[k] / self.timed[k] for k, n in self.pending.items() if self.timed[k]
        )
        return left / self.workers, untimed

    def update(self, kind: str, ok: bool, wall: float | None = None) -> None:
        """Count one finished episode of `kind`; `wall` is its wall time, s (None for an
        episode that did not run)."""
        self.done += 1
        self.fresh += 1
        self.counts[kind] += 1
        self.pending[kind] -= 1
        self.errors += not ok
        if wall is not None:
            self.walls[kind] = self.walls.get(kind, 0.0) + wall
            self.timed[kind] += 1
        if self.bar is not None:
            self.bar.set_postfix_str(f"{self._status()}; {self._left()}")
            self.bar.update(1)
        elif self.lines is not None and time.monotonic() - self.last >= 30:
            self.last = time.monotonic()
            self.lines(self._line())

    def _left(self) -> str:
        seconds, untimed = self.eta()
        if not untimed:
            return f"about {seconds / 60:.1f} min left"
        later = ", ".join(f"{self.pending[k]} {k}" for k in untimed)
        return f"about {seconds / 60:.1f} min left, and {later} episodes not yet timed"

    def _line(self) -> str:
        elapsed = time.monotonic() - self.start
        return (
            f"[{self.done}/{self.total}] {self._status()}; {elapsed / 60:.1f} min elapsed, "
            f"{self._left()}"
        )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.lines is not None and self.fresh:
            self.lines(self._line())
