"""Calibration's fit: the model's response for trial parameters, and least squares on them.

SI units: s, m, kg, N/m, N s/m.
"""

import math
from typing import Sequence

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
DIFF_STEP = 1e-4  # relative step of the finite-difference Jacobian (in log parameters)
LOG_BOUND = math.log(4.0)  # the fit keeps each parameter within a factor 4 of its start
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


class _CannotReach(Exception):
    """Raised inside a fit whose residuals fall too slowly to reach the level it may stop at."""


def least_squares_fit(residuals, start, evaluations, give_up_above=math.inf):
    """Fit (least_squares on the log parameters, within the search bounds).

    A fit whose rms residual lies above give_up_above and fell, over the last
    GIVE_UP_WINDOW iterations' runs, by less than GIVE_UP_FALL of itself, and too slowly to
    come down to give_up_above before the evaluations are spent (each may come with a
    Jacobian), stops there, at its best point, with the Jacobian there and status 0: the
    verdict that the model misses the record by more than that cannot change, and the runs
    of a model that does not explain the record only crawl.
    """
    runs_per_iteration = len(start) + 1
    window = GIVE_UP_WINDOW * runs_per_iteration
    budget = evaluations * runs_per_iteration
    best = {'sum': math.inf}
    history = []

    def tracked(log_change):
        values = residuals(log_change)
        total = float(values @ values)
        if total < best['sum']:
            best.update(sum=total, x=np.array(log_change, float), fun=values)
        history.append(math.sqrt(best['sum'] / values.size))
        if len(history) > window and history[-1] > give_up_above:
            fall = history[-1 - window] - history[-1]
            if (fall < GIVE_UP_FALL * history[-1]
                    and fall / window * (budget - len(history)) < history[-1] - give_up_above):
                raise _CannotReach
        return values

    try:
        return optimize.least_squares(
            tracked, start, jac='2-point', diff_step=DIFF_STEP,
            bounds=(-LOG_BOUND, LOG_BOUND), x_scale=1.0, xtol=1e-10, ftol=1e-12, gtol=1e-12,
            max_nfev=evaluations)
    except _CannotReach:
        x, values = best['x'], best['fun']
        # The forward differences of '2-point', stepping inwards at a bound.
        steps = DIFF_STEP * np.maximum(1.0, np.abs(x)) * np.where(x >= 0, 1.0, -1.0)
        steps = np.where(np.abs(x + steps) > LOG_BOUND, -steps, steps)
        jacobian = np.column_stack([(residuals(x + step * unit) - values) / step
                                    for step, unit in zip(steps, np.eye(x.size))])
        return optimize.OptimizeResult(
            x=x, fun=values, jac=jacobian, status=0, nfev=len(history),
            message=f'the rms residual {history[-1]:.3g} fell by only '
                    f'{history[-1 - window] - history[-1]:.2g} in the last {window} runs, too '
                    f'slowly to reach the limit of the verdict, {give_up_above:.3g}, before '
                    f'the {evaluations} evaluations are spent')
