"""Calibration's fit: the model's response for trial parameters, and least squares on them.

SI units: s, m, kg, N/m, N s/m.
"""

import math
from typing import Callable, Optional, Sequence

import numpy as np
from rotor_impact_sim.core.parameters import ModelParameters, PARAMETER_SPECS, ParameterError
from rotor_impact_sim.core.simulation import Simulation
from rotor_impact_sim.studies.calibration_excitation import Excitation
from rotor_impact_sim.studies.calibration_recording import CalibrationError, Recording
from rotor_impact_sim.studies.calibration_spectrum import Spectrum
from scipy import optimize

DEFAULT_FITTED = ('suspension_stiffness', 'suspension_damping', 'coupling_stiffness',
                  'impact_mass')
FIT_RTOL = 1e-9  # integration tolerances of the fit's runs: their error stays far below what
FIT_ATOL = 1e-12  # a relative parameter step of DIFF_STEP changes in the features
DIFF_STEP = 1e-5  # step of the central-difference Jacobian in log parameters (relative): see
# central_jacobian
LOG_BOUND = math.log(4.0)  # the fit keeps each parameter within a factor 4 of its start
STOP_FALL = 1e-4  # a fit stops when an iteration lowers the sum of squares by less than this
# share of one residual's variance: it is then within about 0.01 standard errors of its optimum
GIVE_UP_WINDOW = 5  # iterations over which a fit's fall in rms residual is measured ...
GIVE_UP_FALL = 0.01  # ... and the relative fall below which a fit far above the noise stops


def check_fitted_names(names: Sequence[str]) -> tuple:
    """Return the names if each is a model parameter that must be > 0; else CalibrationError."""
    names = tuple(names)
    if not names:
        raise CalibrationError('no parameters to fit')
    for name in names:
        spec = PARAMETER_SPECS.get(name)
        if spec is None:
            raise CalibrationError(f'{name!r} is not a model parameter; the four usually '
                                   f'fitted: {", ".join(DEFAULT_FITTED)}')
        if spec.minimum != 0.0:
            raise CalibrationError(f'{name} can be negative: only parameters that are > 0 are '
                                   'fitted (on a log scale)')
        if name in ('excitation_frequency', 'excitation_amplitude', 'excitation_rise_rate',
                    'upper_clearance', 'lower_clearance'):
            raise CalibrationError(f'{name} is measured, not fitted')
    if len(set(names)) != len(names):
        raise CalibrationError(f'a parameter is named twice in {", ".join(names)}')
    return names


class ModelResponse:
    """The model's response spectrum for trial values of the fitted parameters."""

    def __init__(self, base: ModelParameters, recording: Recording, excitation: Excitation,
                 spectrum: Spectrum, names: Sequence[str]):
        try:
            self.base = base.replace(excitation_amplitude=excitation.amplitude,
                                     excitation_rise_rate=excitation.rise_rate,
                                     excitation_frequency=float(excitation.knot_omegas[0]),
                                     upper_clearance=recording.upper_clearance,
                                     lower_clearance=recording.lower_clearance)
        except ParameterError as error:
            raise CalibrationError(f'the recorded excitation or clearances: {error}') from None
        self.names = tuple(names)
        self.recording = recording
        self.excitation = excitation
        self.profile = excitation.profile()
        self.spectrum = spectrum
        # The model's baseplate moves as recorded whatever the fitted values (the excitation
        # is measured, never fitted): its transform is taken once.
        self._baseplate_transform = None
        self.runs = 0
        self.last_impacts = 0
        self.start = np.array([getattr(self.base, n) for n in self.names])
        for name, value in zip(self.names, self.start):
            if not value > 0:
                raise CalibrationError(
                    f'{name} is {value:g} in the base parameters; the fit works on a log scale '
                    f'and needs a positive start (--{name.replace("_", "-")} VALUE)')

    def parameters(self, log_change: np.ndarray) -> ModelParameters:
        """Return the model with the fitted parameters at start * exp(log_change)."""
        values = self.start * np.exp(log_change)
        return self.base.replace(**{n: float(v) for n, v in zip(self.names, values)})

    def run(self, params: ModelParameters) -> tuple:
        """Run the model from rest; return Y and y_z [m] at the recorded stamps."""
        simulation = Simulation(params, rtol=FIT_RTOL, atol=FIT_ATOL)
        simulation.set_excitation_profile(*self.profile)
        self.runs += 1
        t = self.recording.t
        trajectory = simulation.advance(float(t[-1]), t)
        self.last_impacts = int(trajectory.onset_times.size)
        return trajectory.state[:, 0], trajectory.baseplate[:, 0]

    def spectrum_of(self, params: ModelParameters) -> np.ndarray:
        """Return the model's H for the parameters."""
        casing, baseplate = self.run(params)
        t = self.recording.t
        if self._baseplate_transform is None:
            self._baseplate_transform = self.spectrum.transform(t, baseplate)
        return self.spectrum.transform(t, casing) / self._baseplate_transform

    def ratios(self, log_change: np.ndarray) -> np.ndarray:
        """Return the model's H for the fitted parameters at start * exp(log_change)."""
        return self.spectrum_of(self.parameters(log_change))


def central_jacobian(residuals: Callable, x: np.ndarray, at_x: Optional[np.ndarray] = None,
                     step: float = DIFF_STEP, lower: Optional[np.ndarray] = None,
                     upper: Optional[np.ndarray] = None, central: bool = True) -> np.ndarray:
    """Return the Jacobian of residuals at the log parameters x, by central differences.

    Each column is (r(x + h e_k) - r(x - h e_k)) / 2h with h = step in log parameters, i.e.
    the same relative step of every parameter wherever x is (least_squares' own diff_step is
    relative to |x|, which is 0 at the start: it fell back to a step of 1.5e-8). Where x + h
    or x - h would leave the bounds (lower, upper: the search bounds by default), the
    one-sided second-order difference inwards, (-3 r(x) + 4 r(x + h) - r(x + 2h)) / 2h with h
    of the inward sign, takes its place; it needs r(x) (at_x, or one run). The step: the
    lower mode is damped 0.25 %, so the residuals are sharply curved in k_t and m_t. On the
    60-s calibration run, against central differences with a step of 1e-6, a column of
    forward differences errs by 1.3 % with a step of 1e-4 and by up to 8e-4 with 1.5e-8 (the
    integration error, divided by the step); central ones by 2e-4 with a step of 1e-4 (their
    truncation error, of the order of (step / damping)^2) and by less than 1e-5 with 1e-5,
    where the two errors meet. central False: forward differences (r(x + h e_k) - r(x)) / h,
    inwards at a bound, half the runs and an error of the order of step / damping (0.1 %).
    """
    x = np.asarray(x, float)
    lower = np.full(x.size, -LOG_BOUND) if lower is None else lower
    upper = np.full(x.size, LOG_BOUND) if upper is None else upper
    columns = []
    if not central:
        at_x = residuals(x) if at_x is None else at_x
        steps = np.where(x + step > upper, -step, step)
        return np.column_stack([(residuals(x + h * unit) - at_x) / h
                                for h, unit in zip(steps, np.eye(x.size))])
    for k, unit in enumerate(np.eye(x.size)):
        if lower[k] <= x[k] - step and x[k] + step <= upper[k]:
            columns.append((residuals(x + step * unit) - residuals(x - step * unit))
                           / (2 * step))
            continue
        if at_x is None:
            at_x = residuals(x)
        inward = -step if x[k] + step > upper[k] else step
        columns.append((-3 * at_x + 4 * residuals(x + inward * unit)
                        - residuals(x + 2 * inward * unit)) / (2 * inward))
    return np.column_stack(columns)


class _CannotReach(Exception):
    """Raised inside a fit whose residuals fall too slowly to reach the level it may stop at."""


def least_squares_fit(residuals: Callable, start: np.ndarray, evaluations: int,
                      give_up_above: float = math.inf, basis: Optional[np.ndarray] = None,
                      first_jacobian: Optional[np.ndarray] = None) -> optimize.OptimizeResult:
    """Fit (least_squares on the log parameters, within the search bounds).

    basis (n x k, orthonormal; default all n directions): the fit moves the log parameters
    from start only along its columns, the directions the record fixes (calibration_
    identifiability); the result's x and jac are those of all n, jac zero across the others.
    first_jacobian: the Jacobian at start, if known (the runs are not repeated). Its
    Jacobians are central differences (central_jacobian), forward ones where the rms residual
    lies above give_up_above: far from an optimum that could explain the record, a step
    needs only their direction; the one returned, at the end, is central.
    It converges when an iteration lowers the sum of squares by less than STOP_FALL of one
    residual's variance (ftol = STOP_FALL / the residuals' count: the sum is about that
    count times the variance); iterations beyond it only polish digits far below the
    intervals, at a Jacobian each.
    A fit whose rms residual lies above give_up_above and fell, over the last
    GIVE_UP_WINDOW iterations' runs, by less than GIVE_UP_FALL of itself, and too slowly to
    come down to give_up_above before the evaluations are spent (each may come with a
    Jacobian), stops there, at its best point, with the Jacobian there and status 0: the
    verdict that the model misses the record by more than that cannot change, and the runs
    of a model that does not explain the record only crawl.
    """
    start = np.asarray(start, float)
    basis = np.eye(start.size) if basis is None else basis
    if basis.shape[1] == start.size:  # the search bounds, on the coordinates of basis
        lower, upper = basis.T @ (-LOG_BOUND - start), basis.T @ (LOG_BOUND - start)
        lower, upper = np.minimum(lower, upper), np.maximum(lower, upper)
    else:  # a box around start in the fixed directions' coordinates
        lower, upper = np.full(basis.shape[1], -LOG_BOUND), np.full(basis.shape[1], LOG_BOUND)
    runs_per_iteration = basis.shape[1] + 1  # above give_up_above: a point and a forward J
    window = GIVE_UP_WINDOW * runs_per_iteration
    budget = evaluations * runs_per_iteration
    best = {'sum': math.inf}
    history = []
    last = {}  # the point least_squares tried last: it asks for the Jacobian there

    def tracked(coordinates):
        if np.array_equal(last.get('z'), coordinates):  # least_squares starts where we did
            return last['fun']
        values = residuals(start + basis @ coordinates)
        last.update(z=np.array(coordinates, float), fun=values)
        total = float(values @ values)
        if total < best['sum']:
            best.update(sum=total, z=np.array(coordinates, float), fun=values)
        history.append(math.sqrt(best['sum'] / values.size))
        if len(history) > window and history[-1] > give_up_above:
            fall = history[-1 - window] - history[-1]
            if (fall < GIVE_UP_FALL * history[-1]
                    and fall / window * (budget - len(history)) < history[-1] - give_up_above):
                raise _CannotReach
        return values

    def jacobian(coordinates):
        if first_jacobian is not None and not np.any(coordinates):
            return first_jacobian @ basis
        at_x = last['fun'] if np.array_equal(last.get('z'), coordinates) else None
        # Far above the verdict's limit a step needs only a direction: forward differences.
        far = at_x is not None and math.sqrt(float(np.mean(at_x ** 2))) > give_up_above
        return central_jacobian(tracked, coordinates, at_x, lower=lower, upper=upper,
                                central=not far)

    origin = np.clip(np.zeros(basis.shape[1]), lower, upper)
    count = tracked(origin).size
    try:
        fit = optimize.least_squares(
            tracked, origin, jac=jacobian, bounds=(lower, upper), x_scale=1.0, xtol=1e-10,
            ftol=STOP_FALL / count, gtol=1e-12, max_nfev=evaluations)
    except _CannotReach:
        z, values = best['z'], best['fun']
        fit = optimize.OptimizeResult(
            x=z, fun=values, status=0, nfev=len(history),
            jac=central_jacobian(lambda c: residuals(start + basis @ c), z, values,
                                 lower=lower, upper=upper),
            message=f'the rms residual {history[-1]:.3g} fell by only '
                    f'{history[-1 - window] - history[-1]:.2g} in the last {window} runs, too '
                    f'slowly to reach the limit of the verdict, {give_up_above:.3g}, before '
                    f'the {evaluations} evaluations are spent')
    else:
        if math.sqrt(float(np.mean(fit.fun ** 2))) > give_up_above:  # its last was forward
            fit.jac = central_jacobian(lambda c: residuals(start + basis @ c), fit.x, fit.fun,
                                       lower=lower, upper=upper)
    fit.x = start + basis @ fit.x
    fit.jac = fit.jac @ basis.T
    return fit
