"""Many runs at once: a compiled, parallel loop over rows of parameter arrays.

Each row of a (n, N_PARAMETERS) array (see ModelParameters.to_array) is one run from rest to
t_end at constant omega. Nothing but summary numbers leaves the compiled loop, so a sweep of
thousands of runs needs no more memory than one run's samples per core:

    METRIC_* columns of `metrics`: p2p of Y and of Y_t over the window [m], impacts (contact
    onsets) inside the window and in the whole run, a status code (integrator.DONE ...), and
    the p2p of Y - Y_t over the window [m] (the size a section's scatter is judged against);
    `poincare`: Y - Y_t [m] at the excitation's phase 0 (t = kT, T = 2 pi / omega), the last
    n_poincare such instants up to t_end (oldest first), the stroboscopic section of the
    bifurcation diagrams: the same phase at every omega, so that their branches are
    continuous in omega.
"""

import math

from typing import Iterable

from numba import njit, prange
import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import integrator as _integ
from .model import initial_state_packed, switching_functions
from .parameters import INDEX, ModelParameters

METRIC_CASING_P2P = 0
METRIC_BODY_P2P = 1
METRIC_WINDOW_IMPACTS = 2
METRIC_TOTAL_IMPACTS = 3
METRIC_STATUS = 4
METRIC_RELATIVE_P2P = 5
N_METRICS = 6

_I_OMEGA = INDEX['excitation_frequency']


@njit(cache=True, error_model='numpy')
def _one_run(p: NDArray[np.float64], t_end: float, window_start: float, sample_step: float,
             n_poincare: int, rtol: float, atol: float, max_step: float,
             metrics: NDArray[np.float64], poincare: NDArray[np.float64]) -> None:
    omega = p[_I_OMEGA]
    n_window = int(math.floor((t_end - window_start) / sample_step + 1e-9)) + 1
    period = 2.0 * math.pi / omega if omega > 0.0 else 0.0
    n_strobe = n_poincare if omega > 0.0 else 0
    # Window samples and stroboscopic instants merged into one ascending list.
    times = np.empty(n_window + n_strobe)
    is_strobe = np.zeros(n_window + n_strobe, dtype=np.bool_)
    for i in range(n_window):
        # The last sample can land a rounding error past t_end (0.2 + 100 * 1e-3 > 0.3),
        # where the integration never goes.
        times[i] = min(window_start + i * sample_step, t_end)
    # The last multiple of the period up to t_end (a rounding error past it counts as at it).
    last_period = math.floor(t_end / period + 1e-9) if omega > 0.0 else 0
    for j in range(n_strobe):
        times[n_window + j] = min((last_period - (n_strobe - 1 - j)) * period, t_end)
        is_strobe[n_window + j] = True
    order = np.argsort(times, kind='mergesort')
    times = times[order]
    is_strobe = is_strobe[order]
    # NaN, not leftover memory, in any sample the integration does not reach (a strobe
    # instant before t = 0 when t_end is shorter than n_poincare periods).
    states = np.full((times.shape[0], 6), np.nan)
    forces = np.empty((times.shape[0], 2))
    x = initial_state_packed(p)
    tstate = np.zeros(_integ.N_TSTATE)
    # Initial contact modes from the state (a body resting on a stop in the absolute reading).
    upper, lower = switching_functions(x[0], x[1], x[2], x[3], p)
    tstate[_integ.T_UPPER] = 1.0 if upper > 0.0 else 0.0
    tstate[_integ.T_LOWER] = 1.0 if lower > 0.0 else 0.0
    profile_t = np.zeros(1)
    profile_omega = np.full(1, omega)
    profile_theta = np.zeros(1)
    capacity = 1024
    ev_t = np.empty(capacity)
    ev_stop = np.empty(capacity, dtype=np.int8)
    ev_kind = np.empty(capacity, dtype=np.int8)
    ev_rate = np.empty(capacity)
    sample_index = 0
    window_impacts = 0
    total_impacts = 0
    status = _integ.EVENTS_FULL
    while status == _integ.EVENTS_FULL:
        status, sample_index, n_events = _integ.integrate(
            t_end, x, tstate, p, profile_t, profile_omega, profile_theta, rtol, atol,
            max_step, 0.0, times, states, forces, sample_index,
            ev_t, ev_stop, ev_kind, ev_rate, 0, 100_000_000)
        for e in range(n_events):
            if ev_kind[e] == _integ.ONSET:
                total_impacts += 1
                if ev_t[e] >= window_start:
                    window_impacts += 1
    metrics[METRIC_STATUS] = status
    metrics[METRIC_WINDOW_IMPACTS] = window_impacts
    metrics[METRIC_TOTAL_IMPACTS] = total_impacts
    if status != _integ.DONE:
        metrics[METRIC_CASING_P2P] = np.nan
        metrics[METRIC_BODY_P2P] = np.nan
        metrics[METRIC_RELATIVE_P2P] = np.nan
        poincare[:] = np.nan
        return
    y_max = -np.inf
    y_min = np.inf
    yt_max = -np.inf
    yt_min = np.inf
    relative_max = -np.inf
    relative_min = np.inf
    j = 0
    for i in range(times.shape[0]):
        if is_strobe[i]:
            poincare[j] = states[i, 0] - states[i, 2]
            j += 1
        else:
            y_max = max(y_max, states[i, 0])
            y_min = min(y_min, states[i, 0])
            yt_max = max(yt_max, states[i, 2])
            yt_min = min(yt_min, states[i, 2])
            relative_max = max(relative_max, states[i, 0] - states[i, 2])
            relative_min = min(relative_min, states[i, 0] - states[i, 2])
    for jj in range(j, poincare.shape[0]):
        poincare[jj] = np.nan
    metrics[METRIC_CASING_P2P] = y_max - y_min
    metrics[METRIC_BODY_P2P] = yt_max - yt_min
    metrics[METRIC_RELATIVE_P2P] = relative_max - relative_min


@njit(cache=True, parallel=True)
def _sweep(rows: NDArray[np.float64], t_end: float, window_start: float, sample_step: float,
           n_poincare: int, rtol: float, atol: float, max_step: float
           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n = rows.shape[0]
    # NaN until a run writes its metrics: a run whose samples cannot be allocated inside
    # prange leaves no error behind, only its row untouched.
    metrics = np.full((n, N_METRICS), np.nan)
    poincare = np.empty((n, max(n_poincare, 1)))
    for i in prange(n):
        _one_run(rows[i], t_end, window_start, sample_step, n_poincare, rtol, atol,
                 max_step, metrics[i], poincare[i])
    return metrics, poincare[:, :n_poincare]


def run_rows(rows: ArrayLike, t_end: float = 10.0, window: tuple[float, float] = (8.0, 10.0),
             sample_step: float = 1e-4, n_poincare: int = 0, rtol: float = 1e-7,
             atol: float = 1e-10, max_step: float = 2e-3
             ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Run every row of a packed parameter array; returns (metrics, poincare) arrays.

    window must end at t_end; sample_step [s] is the spacing of the samples p2p is read from.
    Runs in parallel on all cores numba may use (NUMBA_NUM_THREADS).
    """
    rows = np.ascontiguousarray(np.atleast_2d(rows), dtype=float)
    if window[1] != t_end:
        raise ValueError(f'the window must end at t_end = {t_end} s, got {window}')
    if not 0.0 <= window[0] < t_end:
        raise ValueError(f'the window {window} must start in [0, t_end)')
    too_large = (f'their samples over [{window[0]:g}, {t_end:g}] s every {sample_step:g} s '
                 'could not be allocated')
    try:
        metrics, poincare = _sweep(rows, float(t_end), float(window[0]), float(sample_step),
                                   int(n_poincare), float(rtol), float(atol), float(max_step))
    except SystemError as error:
        # A MemoryError inside prange reaches Python, if at all, wrapped in SystemErrors.
        cause: BaseException = error
        while isinstance(cause, SystemError) and cause.__cause__ is not None:
            cause = cause.__cause__
        if isinstance(cause, MemoryError):
            raise MemoryError(f'runs never ran: {too_large}') from None
        raise
    never_ran = int(np.count_nonzero(np.isnan(metrics[:, METRIC_STATUS])))
    if never_ran:
        raise MemoryError(f'{never_ran} of {rows.shape[0]} runs never ran: {too_large}')
    return metrics, poincare


def pack(parameter_sets: Iterable[ModelParameters]) -> NDArray[np.float64]:
    """Stack ModelParameters into the (n, N_PARAMETERS) array run_rows takes."""
    return np.array([p.to_array() for p in parameter_sets])
