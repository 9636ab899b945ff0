"""Running many simulations: batches, local cores or a Dask cluster, resumable, with progress.

Rows of packed parameters are cut into batches; each batch is one call of the compiled
parallel sweep (core.sweep.run_rows), on this machine or on a Dask worker. A finished batch
is written to the cache directory at once, under a name that is a hash of its rows and
settings, so Ctrl-C loses at most the batches still running and the same command run again
picks up where it stopped.
"""

from dataclasses import asdict, dataclass
import hashlib
import json
import os
from pathlib import Path
import sys
import time

import numpy as np

from ..core.sweep import N_METRICS, run_rows

MAX_GRID_BYTES = 2 * 1024 ** 3  # refuse result arrays larger than this before starting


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
        if not (0 < self.rtol < 1 and self.atol > 0):
            raise ValueError(f'need 0 < rtol < 1 and atol > 0, got {self.rtol}, {self.atol}')

    def tightened(self, factor=10.0):
        """Return these settings with both tolerances divided by factor (convergence check)."""
        values = asdict(self)
        values.update(rtol=self.rtol / factor, atol=self.atol / factor)
        return RunSettings(**values)


class Interrupted(Exception):
    """Ctrl-C during a sweep; what finished is in the cache."""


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
        """Return the dask.distributed Client for --scheduler (created on first use)."""
        if self._client is None:
            from dask.distributed import Client
            self._client = Client(self.scheduler)
        return self._client

    def run(self, rows, settings, label='runs'):
        """Metrics (n, N_METRICS) and Poincare sections (n, n_poincare) for every row."""
        rows = np.ascontiguousarray(np.atleast_2d(rows), dtype=float)
        n = rows.shape[0]
        if n == 0:
            raise ValueError('nothing to run: the grid is empty')
        result_bytes = n * (N_METRICS + settings.n_poincare) * 8
        if result_bytes > MAX_GRID_BYTES:
            raise MemoryError(f'{n} runs with {settings.n_poincare} Poincare points each need '
                              f'{result_bytes / 1024 ** 3:.1f} GiB of results; the limit is '
                              f'{MAX_GRID_BYTES / 1024 ** 3:.0f} GiB: use a coarser grid')
        metrics = np.empty((n, N_METRICS))
        sections = np.empty((n, settings.n_poincare))
        size = self._batch_size()
        batches = [slice(i, min(i + size, n)) for i in range(0, n, size)]
        progress = Progress(n, label, self.progress)
        pending = []
        for where in batches:
            path = self._cache_path(rows[where], settings)
            if path is not None and path.is_file():
                with np.load(path) as saved:
                    metrics[where], sections[where] = saved['metrics'], saved['poincare']
                progress.advance(where.stop - where.start)
            else:
                pending.append((where, path))
        if self.cache_dir is not None:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
        try:
            if self.scheduler:
                self._run_dask(rows, settings, pending, metrics, sections, progress)
            else:
                for where, path in pending:
                    m, s = _run_batch(rows[where], settings)
                    self._store(where, path, m, s, metrics, sections, progress)
        except KeyboardInterrupt:
            raise Interrupted('interrupted: finished batches are saved; run the same command '
                              'again to resume') from None
        return metrics, sections

    def _store(self, where, path, m, s, metrics, sections, progress):
        metrics[where], sections[where] = m, s
        if path is not None:
            tmp = path.with_suffix('.tmp.npz')
            np.savez(tmp, metrics=m, poincare=s)
            os.replace(tmp, path)  # atomic: a killed run never leaves half a batch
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
