"""The randomized safety sweep: thousands of random scenarios in the lock-step simulator, judged
by the physics, on one core, a local process pool or a Dask cluster, with the same rows whichever.

`run_sweep(config, count=..., seed=...)` draws the cases (`racecar.sweep.families`, or the
progress family's, `racecar.sweep.progress`) in the calling process, hands them out in chunks,
runs and judges each (`racecar.sweep.judge`, `racecar.sweep.progress_judge`) and returns a
`SweepResult`: one row a run in index order, and a summary. A run depends only on
(seed, index) and the config, never on which worker ran it or when, so `workers` and `cluster`
change the time and nothing else (tests/test_sweep.py checks it for the pool and a
`distributed.LocalCluster`).

The summary is `racecar.sweep.summary`'s. On a cluster, a progress sweep's worlds folder (or
its maps) must be at the same path on every worker: the cases name the map files.

This module owns running many cases. It does not draw or judge a case
(`racecar.sweep.families`, `racecar.sweep.judge`), add them up (`racecar.sweep.summary`) or
parse the command line (`racecar.sweep.cli`).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from itertools import repeat
from pathlib import Path
from typing import Any, TextIO

from racecar.config import Config
from racecar.errors import ConfigError, install_hint
from racecar.sweep.families import FAMILIES, Case, draw_cases
from racecar.sweep.judge import Outcome, run_case
from racecar.sweep.lanes import PublishedMap
from racecar.sweep.progress import PROGRESS, ProgressCase, draw_progress_cases
from racecar.sweep.progress_judge import ProgressOutcome, run_progress_case
from racecar.sweep.summary import row, summarize

CHUNK = 10  # cases a task: a second of work, so handing them out costs little
CONNECT_TIMEOUT_S = 30.0  # reaching a cluster's scheduler


AnyCase = Case | ProgressCase
AnyOutcome = Outcome | ProgressOutcome


@dataclass(frozen=True, slots=True)
class SweepResult:
    rows: list[dict[str, Any]]  # one a run, by index: the scenario and the verdict, JSON-safe
    summary: dict[str, Any]
    outcomes: list[AnyOutcome]
    cases: list[AnyCase]


def config_table(config: Config) -> dict[str, Any]:
    """`config` as the table `run_scenario` merges a scenario over, preset "custom": its
    preset's values are already in it, so parsing the table gives `config` back."""

    def table(section: Any) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(section):
            value = getattr(section, f.name)
            if dataclasses.is_dataclass(value):
                out[f.name] = table(value)
            elif isinstance(value, enum.Enum):
                out[f.name] = value.value
            elif isinstance(value, tuple):
                out[f.name] = list(value)
            elif isinstance(value, Mapping):  # a controller's options
                out[f.name] = dict(value)
            else:
                out[f.name] = value
        return out

    return table(config) | {"preset": "custom"}


def _run_chunk(cases: Sequence[AnyCase], base: Mapping[str, Any]) -> list[AnyOutcome]:
    return [run_progress_case(case, base) if isinstance(case, ProgressCase)
            else run_case(case, base) for case in cases]


def draw_sweep_cases(count: int, seed: int, families: Sequence[str], config: Config,
                     worlds: Path | None = None,
                     maps: Sequence[PublishedMap] = ()) -> list[AnyCase]:
    """A sweep's cases: `draw_cases` of the safety families, or the progress family's alone
    (`racecar.sweep.progress`: its worlds written into `worlds`, or on `maps`)."""
    if PROGRESS not in families:
        if maps:
            raise ConfigError("--maps: only the progress family drives on maps")
        return list(draw_cases(count, seed, families))
    if len(families) > 1:
        raise ConfigError(f"families: {PROGRESS} runs alone (its runs are judged on progress, "
                          f"not on stopping)")
    return list(draw_progress_cases(count, seed, config, worlds, maps))


def iter_outcomes(cases: Sequence[AnyCase], base: Mapping[str, Any], workers: int = 1,
                  cluster: str | None = None) -> Iterator[list[AnyOutcome]]:
    """Every case over `base` (a config table), a chunk at a time in case order: in this
    process (`workers` 1), a pool of `workers` processes, or on the Dask cluster whose
    scheduler is at `cluster`. In order, so rows can be written as they come."""
    if workers < 1:
        raise ConfigError(f"workers = {workers}: must be at least 1")
    chunks = [list(cases[i:i + CHUNK]) for i in range(0, len(cases), CHUNK)]
    if cluster is not None:
        yield from _on_cluster(chunks, base, cluster)
    elif workers == 1:
        yield from (_run_chunk(c, base) for c in chunks)
    else:
        with ProcessPoolExecutor(workers) as pool:
            try:
                yield from pool.map(_run_chunk, chunks, repeat(base))
            finally:
                pool.shutdown(cancel_futures=True)


def _on_cluster(chunks: list[list[AnyCase]], base: Mapping[str, Any],
                address: str) -> Iterator[list[AnyOutcome]]:
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError(f"--cluster needs Dask distributed: {install_hint('cluster')}") \
            from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as err:
        raise ConfigError(f"cluster {address}: cannot reach its scheduler: {err}") from None
    with client:
        shared = client.scatter(dict(base), broadcast=True)
        futures = client.map(_run_chunk, chunks, base=shared, pure=False)
        for future in futures:  # all are queued; they are collected in order
            yield future.result()


def run_cases(cases: Sequence[AnyCase], base: Mapping[str, Any], workers: int = 1,
              cluster: str | None = None) -> list[AnyOutcome]:
    """`iter_outcomes`, all of them."""
    return [o for chunk in iter_outcomes(cases, base, workers, cluster) for o in chunk]


class Progress:
    """How far a sweep is, on stderr: a bar redrawn in place on a terminal, else a plain line at
    each tenth (a log file or CI gets ten lines, not thousands)."""

    def __init__(self, total: int, stream: TextIO | None = None) -> None:
        self.total, self.stream = total, stream or sys.stderr
        self.tty = self.stream.isatty()
        self.started = time.perf_counter()
        self.tenths = 0

    def __call__(self, done: int) -> None:
        elapsed = time.perf_counter() - self.started
        left = elapsed * (self.total - done) / done if done else math.inf
        text = f"{done}/{self.total} runs, {elapsed:.0f} s, {left:.0f} s left"
        if self.tty:
            filled = 30 * done // max(self.total, 1)
            end = "\n" if done >= self.total else ""
            print(f"\r[{'#' * filled}{'.' * (30 - filled)}] {text}", end=end, file=self.stream,
                  flush=True)
        elif 10 * done // max(self.total, 1) > self.tenths:
            self.tenths = 10 * done // max(self.total, 1)
            print(f"sweep: {text}", file=self.stream, flush=True)


def run_sweep(config: Config, *, count: int, seed: int, families: Sequence[str] | None = None,
              workers: int = 1, cluster: str | None = None, progress: bool = False,
              on_rows: Callable[[list[dict[str, Any]]], None] | None = None,
              worlds: Path | None = None, maps: Sequence[PublishedMap] = ()) -> SweepResult:
    """`count` random runs of `families` (the safety families by default) drawn from `seed`,
    with `config`; `on_rows` gets the rows a chunk at a time, in index order, as they finish.
    The progress family writes its worlds into `worlds`, or drives on `maps`."""
    cases = draw_sweep_cases(count, seed, FAMILIES if families is None else families, config,
                             worlds, maps)
    started = time.perf_counter()
    show = Progress(len(cases)) if progress else None
    outcomes: list[AnyOutcome] = []
    rows: list[dict[str, Any]] = []
    for chunk in iter_outcomes(cases, config_table(config), workers, cluster):
        done = len(outcomes)
        new = [row(c, o) for c, o in zip(cases[done:done + len(chunk)], chunk, strict=True)]
        outcomes += chunk
        rows += new
        if on_rows:
            on_rows(new)
        if show:
            show(len(outcomes))
    summary = summarize(outcomes) | {"wall_s": round(time.perf_counter() - started, 1)}
    return SweepResult(rows, summary, outcomes, cases)
