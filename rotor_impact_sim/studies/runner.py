"""Running many simulations: batches, local cores or a Dask cluster, resumable, with progress.

Rows of packed parameters are cut into batches; each batch is one call of the compiled
parallel sweep (core.sweep.run_rows), on this machine or on a Dask worker. A finished batch
is written to the cache directory at once, under a name that is a hash of its rows and
settings, so Ctrl-C loses at most the batches still running and the same command run again
picks up where it stopped.
"""

import contextlib
from dataclasses import asdict, dataclass
import hashlib
import json
import math
import os
from pathlib import Path
import signal
import sys
import threading
import time
import zipfile

import numba
import numpy as np
from rotor_impact_sim.core import integrator
from rotor_impact_sim.core.parameters import INDEX
from rotor_impact_sim.core.sweep import METRIC_STATUS, N_METRICS, run_rows
from rotor_impact_sim.studies.output import replace_atomically

# Why a run gave no result, by the integrator's status.
FAILURES = {
    integrator.DIVERGED: f'diverged (|Y| or |Y_t| beyond {integrator.DIVERGENCE_LIMIT:g} m, or '
                         "not finite: the excitation drives the motion out of the model's range)",
    integrator.STEP_UNDERFLOW: 'stopped on a step size underflow (motion too fast to follow)',
    integrator.STEP_LIMIT: 'stopped at the step limit (motion too fast to follow)'}

# Refused before starting: more memory than this for the results and the samples of the runs
# in flight, or more runs than this (hours of work on a few cores, and the grid's rows alone
# take hundreds of bytes each).
MAX_MEMORY_BYTES = 2 * 1024 ** 3
MAX_RUNS = 1_000_000
# Bytes per sample of one run in core.sweep._one_run: its time (8), strobe flag (1), sort
# order (8) and sorted copies (9), state (6 x 8) and contact forces (2 x 8).
SAMPLE_BYTES = 90
SCHEDULER_TIMEOUT = 3.0  # s to reach a Dask scheduler before giving up


@dataclass(frozen=True)
class RunSettings:
    """How each run of a sweep is integrated and read (SI units: s)."""

    t_end: float = 10.0
    window_start: float = 8.0
    sample_step: float = 1e-4
    n_poincare: int = 0
    rtol: float = 1e-6
    atol: float = 1e-9
    max_step: float = 2e-3

    def __post_init__(self):
        if not (self.t_end > 0 and 0 <= self.window_start < self.t_end):
            raise ValueError(f'need 0 <= window start < t_end, got window start '
                             f'{self.window_start} s, t_end {self.t_end} s')
        if not (0 < self.sample_step <= self.t_end - self.window_start):
            raise ValueError(f'sample step {self.sample_step} s must be > 0 and fit the window')
        if self.n_poincare < 0:
            raise ValueError(f'n_poincare must be >= 0, got {self.n_poincare}')
        if not math.isfinite((self.t_end - self.window_start) / self.sample_step):
            raise ValueError(f'the window [{self.window_start}, {self.t_end}] s holds more '
                             f'samples every {self.sample_step} s than can be counted')
        # An infinite atol would accept any step: results, but meaningless ones.
        if not (0 < self.rtol < 1 and 0 < self.atol < math.inf):
            raise ValueError(f'need 0 < rtol < 1 and a finite atol > 0, got {self.rtol}, '
                             f'{self.atol}')

    def samples_per_run(self) -> int:
        """Return how many samples one run holds: the window's and the Poincare points."""
        return math.floor((self.t_end - self.window_start) / self.sample_step + 1e-9) + 1 \
            + self.n_poincare

    def tightened(self, factor=10.0):
        """Return these settings with both tolerances divided by factor (convergence check)."""
        values = asdict(self)
        values.update(rtol=self.rtol / factor, atol=self.atol / factor)
        return RunSettings(**values)


class Interrupted(Exception):
    """Ctrl-C during a sweep; what finished is in the cache."""


def check_plan(n_runs: int, settings: RunSettings, concurrent: int | None = None) -> None:
    """Refuse (MemoryError naming the numbers) a sweep too large to run, before any work.

    Counts the results of all n_runs and the samples of the runs in flight at once:
    concurrent of them, by default one per thread of the compiled sweep.
    """
    if n_runs > MAX_RUNS:
        raise MemoryError(f'{n_runs} runs asked for; at most {MAX_RUNS} in one command: use '
                          'coarser steps or fewer values')
    concurrent = concurrent or numba.get_num_threads()
    result_bytes = n_runs * (N_METRICS + settings.n_poincare) * 8
    sample_bytes = min(n_runs, concurrent) * settings.samples_per_run() * SAMPLE_BYTES
    if result_bytes + sample_bytes > MAX_MEMORY_BYTES:
        raise MemoryError(
            f'{n_runs} runs need {result_bytes / 1024 ** 3:.3g} GiB of results and '
            f'{sample_bytes / 1024 ** 3:.3g} GiB for the samples of the '
            f'{min(n_runs, concurrent)} run(s) in flight ({settings.samples_per_run()} '
            f'samples each: every {settings.sample_step:g} s over [{settings.window_start:g}, '
            f'{settings.t_end:g}] s, and {settings.n_poincare} Poincare points); the limit is '
            f'{MAX_MEMORY_BYTES / 1024 ** 3:.0f} GiB: use a coarser grid or a shorter window')


@contextlib.contextmanager
def _sigint_deferred():
    """Record Ctrl-C instead of raising it while compiled code runs; yields the record.

    A KeyboardInterrupt raised while numba's parallel sweep returns surfaces as a SystemError
    and loses the batch; recorded, it is acted on between batches.
    """
    pressed = threading.Event()
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is signal.SIG_IGN):
        yield pressed
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: pressed.set())
    try:
        yield pressed
    finally:
        signal.signal(signal.SIGINT, previous)


def _run_batch(rows, settings):
    """One batch: module-level so Dask can ship it to workers by reference."""
    return run_rows(rows, t_end=settings.t_end, window=(settings.window_start, settings.t_end),
                    sample_step=settings.sample_step, n_poincare=settings.n_poincare,
                    rtol=settings.rtol, atol=settings.atol, max_step=settings.max_step)


class Progress:
    """A one-line progress bar on stderr (only when it is a terminal, unless forced)."""

    def __init__(self, total, label, enabled=None):
        self.total = total
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.start = time.perf_counter()
        self.done = 0

    def advance(self, count):
        self.done += count
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        eta = elapsed / self.done * (self.total - self.done) if self.done else 0.0
        filled = int(30 * self.done / max(self.total, 1))
        sys.stderr.write(f'\r{self.label} [{"#" * filled}{"." * (30 - filled)}] '
                         f'{self.done}/{self.total} runs {elapsed:6.1f} s, eta {eta:5.1f} s')
        if self.done >= self.total:
            sys.stderr.write('\n')
        sys.stderr.flush()


class Runner:
    """Runs packed parameter rows on local cores (default) or a Dask scheduler."""

    def __init__(self, cache_dir=None, scheduler=None, batch_size=None, progress=None):
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None
        if self.cache_dir is not None and self.cache_dir.is_symlink():
            raise ValueError(f'the cache folder {self.cache_dir} is a symbolic link; analyze '
                             'writes only into folders it owns')
        self.scheduler = scheduler
        self.batch_size = batch_size
        self.progress = progress
        self._client = None

    def close(self):
        """Close the Dask client, if one was opened."""
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _batch_size(self):
        if self.batch_size:
            return self.batch_size
        # Small enough that Ctrl-C and the progress bar respond within about a second,
        # large enough to keep every core busy inside one compiled call.
        return 8 * (os.cpu_count() or 1)

    def _cache_path(self, rows, settings):
        if self.cache_dir is None:
            return None
        digest = hashlib.sha256()
        digest.update(np.ascontiguousarray(rows).tobytes())
        digest.update(json.dumps(asdict(settings), sort_keys=True).encode())
        return self.cache_dir / f'{digest.hexdigest()[:24]}.npz'

    def client(self):
        """Return the dask.distributed Client for --scheduler (connected on first use).

        ValueError naming the address if the scheduler cannot be reached within
        SCHEDULER_TIMEOUT.
        """
        if self._client is None:
            from dask.distributed import Client
            try:
                self._client = Client(self.scheduler, timeout=SCHEDULER_TIMEOUT)
            except (OSError, TimeoutError, ValueError, TypeError) as error:
                raise ValueError(f'--scheduler: cannot reach a Dask scheduler at '
                                 f'{self.scheduler} within {SCHEDULER_TIMEOUT:g} s: '
                                 f'{error}') from None
        return self._client

    def _load_cached(self, path, count, settings):
        """(metrics, poincare) of a cache entry, or None if there is none or it is damaged."""
        if path is None or not path.is_file():
            return None
        try:
            with np.load(path) as saved:
                metrics, sections = saved['metrics'], saved['poincare']
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as error:
            problem = f'unreadable ({error})'
        else:
            if (metrics.shape == (count, N_METRICS)
                    and sections.shape == (count, settings.n_poincare)):
                return metrics, sections
            problem = (f'holds metrics {metrics.shape} and Poincare points {sections.shape}, '
                       f'not ({count}, {N_METRICS}) and ({count}, {settings.n_poincare})')
        print(f'warning: cache entry {path} {problem}: ignored, its runs are computed again',
              file=sys.stderr)
        return None

    def run(self, rows, settings, label='runs'):
        """Metrics (n, N_METRICS) and Poincare sections (n, n_poincare) for every row."""
        rows = np.ascontiguousarray(np.atleast_2d(rows), dtype=float)
        n = rows.shape[0]
        if n == 0:
            raise ValueError('nothing to run: the grid is empty')
        check_plan(n, settings)
        metrics = np.empty((n, N_METRICS))
        sections = np.empty((n, settings.n_poincare))
        size = self._batch_size()
        batches = [slice(i, min(i + size, n)) for i in range(0, n, size)]
        progress = Progress(n, label, self.progress)
        pending = []
        for where in batches:
            path = self._cache_path(rows[where], settings)
            cached = self._load_cached(path, where.stop - where.start, settings)
            if cached is not None:
                metrics[where], sections[where] = cached
                progress.advance(where.stop - where.start)
            else:
                pending.append((where, path))
        if self.cache_dir is not None:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
        try:
            if self.scheduler:
                self._run_dask(rows, settings, pending, metrics, sections, progress)
            else:
                self._run_local(rows, settings, pending, metrics, sections, progress)
        except KeyboardInterrupt:
            raise Interrupted(self._interrupted_message(progress)) from None
        _report_failures(rows, metrics, label)
        return metrics, sections

    def _interrupted_message(self, progress):
        if self.cache_dir is None:
            return f'interrupted after {progress.done} of {progress.total} runs; nothing kept'
        return (f'interrupted: {progress.done} of {progress.total} runs are kept in '
                f'{self.cache_dir}; run the same command again to resume')

    def _run_local(self, rows, settings, pending, metrics, sections, progress):
        with _sigint_deferred() as ctrl_c:
            for where, path in pending:
                m, s = _run_batch(rows[where], settings)
                self._store(where, path, m, s, metrics, sections, progress)
                if ctrl_c.is_set():
                    raise KeyboardInterrupt

    def _store(self, where, path, m, s, metrics, sections, progress):
        metrics[where], sections[where] = m, s
        if path is not None:
            with replace_atomically(path) as stream:
                np.savez(stream, metrics=m, poincare=s)
        progress.advance(where.stop - where.start)

    def _run_dask(self, rows, settings, pending, metrics, sections, progress):
        from dask.distributed import as_completed
        client = self.client()
        futures = {client.submit(_run_batch, rows[where], settings, pure=False): (where, path)
                   for where, path in pending}
        try:
            for future in as_completed(futures):
                where, path = futures[future]
                m, s = future.result()
                self._store(where, path, m, s, metrics, sections, progress)
        except KeyboardInterrupt:
            client.cancel(list(futures))
            raise


def failures_line(rows: np.ndarray, metrics: np.ndarray, label: str) -> str:
    """Return one line saying which runs gave no result and why, or '' if all did."""
    status = metrics[:, METRIC_STATUS]
    failed = status != integrator.DONE
    if not np.any(failed):
        return ''
    reasons = []
    for code in np.unique(status[failed]):
        count = int(np.count_nonzero(status == code))
        reasons.append(f'{count} {FAILURES.get(int(code), f"failed (status {int(code)})")}')
    amplitudes = np.unique(rows[failed, INDEX['excitation_amplitude']])
    eccentricities = np.unique(rows[failed, INDEX['eccentricity']])
    return (f'{int(np.count_nonzero(failed))} of {rows.shape[0]} runs of the {label} gave no '
            f'result: {"; ".join(reasons)}; their excitation: excitation_amplitude (A) '
            f'{", ".join(f"{a:g}" for a in amplitudes[:5])} m, eccentricity (e_T) '
            f'{", ".join(f"{e:g}" for e in eccentricities[:5])} m')


def _report_failures(rows, metrics, label):
    """Refuse (ValueError) if no run gave a result; warn on stderr if some did not."""
    line = failures_line(rows, metrics, label)
    if not line:
        return
    if np.all(metrics[:, METRIC_STATUS] != integrator.DONE):
        raise ValueError(line)
    print(f'warning: {line}; their values are NaN', file=sys.stderr, flush=True)
