"""Calibration's features: the casing's response spectrum to the baseplate, and its noise.

SI units: s, m, rad/s.
"""

from dataclasses import dataclass
import math

import numpy as np
from rotor_impact_sim.core.parameters import ModelParameters
from rotor_impact_sim.studies.calibration_excitation import Excitation
from rotor_impact_sim.studies.calibration_recording import CalibrationError, Recording, SensorNoise
from scipy import signal

BAND_MARGIN = 2.0  # rad/s inside the swept band's ends, where the spectrum of a ramp frays
MIN_EXCITED = 0.3  # bins whose baseplate spectrum is below this fraction of the band's median


@dataclass(frozen=True)
class Spectrum:
    """The casing's response to the baseplate over the record, bin by bin.

    Both signals are put on one uniform grid (linear interpolation, which fills the gaps of
    skipped ticks; applied alike to the model) and Fourier transformed over the whole record;
    H = Y(omega) / y_z(omega) at the bins where the baseplate carries its motion. For a linear
    machine that starts at rest and has rung out by the end, H is its transfer function.
    """

    grid: np.ndarray  # s
    bins: np.ndarray  # indices of the rfft bins used
    frequency: np.ndarray  # rad/s of those bins

    def transform(self, t: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Return the Fourier transform at the bins of a signal sampled at the stamps t."""
        return np.fft.rfft(np.interp(self.grid, t, values))[self.bins]

    def ratios(self, t: np.ndarray, casing: np.ndarray, baseplate: np.ndarray) -> np.ndarray:
        """Return H at the bins (complex) of signals sampled at the stamps t."""
        return self.transform(t, casing) / self.transform(t, baseplate)

    def noise_power(self, t: np.ndarray) -> float:
        """Return E|n|^2 / s^2 at a bin, n the transform of white noise of rms s at the stamps t.

        The grid's values are the states' own, or lie between two: each state enters the
        transform with the weight c_k it has summed over the grid, and E|n|^2 = s^2 sum c_k^2.
        Without gaps that is the grid's length N; a record that lost a share of its states
        has fewer of them, each weighing more, and a noisier spectrum (2.3 N with 42 % lost
        in clusters). Exact below the frequency whose period is a gap's length; above it the
        interpolation between two states smooths what it weighs, by less than 2 % for gaps up
        to 5 ms at 160 rad/s.
        """
        grid = self.grid
        before = np.clip(np.searchsorted(t, grid, side='right') - 1, 0, t.size - 2)
        into = (grid - t[before]) / (t[before + 1] - t[before])
        weight = (np.bincount(before, 1.0 - into, t.size)
                  + np.bincount(before + 1, into, t.size))
        return float(weight @ weight)


def response_spectrum(recording: Recording, excitation: Excitation,
                      margin: float = BAND_MARGIN) -> Spectrum:
    """Choose the bins: inside the swept band (less margin [rad/s]), with baseplate motion."""
    t = recording.t
    step = float(np.median(np.diff(t)))
    grid = t[0] + step * np.arange(int(math.floor((t[-1] - t[0]) / step)) + 1)
    frequency = 2 * math.pi * np.fft.rfftfreq(grid.size, step)
    excited = np.abs(np.fft.rfft(np.interp(grid, t, recording.baseplate)))
    low = float(np.min(excitation.knot_omegas)) + margin
    high = float(np.max(excitation.knot_omegas)) - margin
    band = (frequency >= low) & (frequency <= high)
    if not np.any(band):
        raise CalibrationError(
            f'the excitation stays between {low - margin:.1f} and {high + margin:.1f} rad/s: '
            'a band too narrow to calibrate in (record a ramp through the resonances: '
            'docs/calibration.md)')
    band &= excited >= MIN_EXCITED * np.median(excited[band])
    bins = np.nonzero(band)[0]
    return Spectrum(grid, bins, frequency[bins])


def modal_start(spectrum: Spectrum, ratios: np.ndarray, suspended_mass: float) -> dict:
    """k_1, k_t, m_t of the undamped two-mass machine with the record's peaks and notch.

    The two largest peaks of |H| are the natural frequencies w_1 < w_2, its deepest point
    between them the notch w_a = sqrt(k_t / m_t) of the tuned body; with the suspended mass
    M = m + m_R: w_1^2 w_2^2 = k_1 w_a^2 / M and w_1^2 + w_2^2 = (k_1 + k_t) / M + w_a^2. Only
    a starting point for the fit (the sharp, lightly damped lower mode leaves the fit's
    residuals a narrow valley); {} if the spectrum does not show two peaks.
    """
    level = np.log(np.abs(ratios))
    peaks, properties = signal.find_peaks(level, prominence=0.5)
    if peaks.size < 2:
        return {}
    lower, upper = np.sort(peaks[np.argsort(properties['prominences'])[-2:]])
    notch = lower + int(np.argmin(level[lower:upper + 1]))
    if not 0 < lower < notch < upper < level.size - 1:
        return {}
    spacing = spectrum.frequency[1] - spectrum.frequency[0]

    def vertex(i):  # the parabola through three bins peaks between them
        a, b, c = level[i - 1:i + 2]
        curvature = a - 2 * b + c
        return spectrum.frequency[i] + (0.5 * (a - c) / curvature * spacing
                                        if curvature != 0 else 0.0)

    w_1, w_2, w_a = vertex(lower), vertex(upper), vertex(notch)
    k_1 = suspended_mass * w_1 ** 2 * w_2 ** 2 / w_a ** 2
    k_t = suspended_mass * (w_1 ** 2 + w_2 ** 2 - w_a ** 2) - k_1
    if not (k_1 > 0 and k_t > 0):
        return {}
    return {'suspension_stiffness': k_1, 'coupling_stiffness': k_t,
            'impact_mass': k_t / w_a ** 2}


def modal_start_from_stiffness(spectrum: Spectrum, ratios: np.ndarray,
                               base: ModelParameters) -> dict:
    """m, k_t, m_t of the undamped two-mass machine with the record's peaks, notch and k_1.

    modal_start with the scale fixed by a known k_1 instead of m + m_R: the same peaks and
    notch give M = k_1 w_a^2 / (w_1^2 w_2^2), and m = M - m_R.
    """
    probe = modal_start(spectrum, ratios, base.suspended_mass)
    if not probe:
        return {}
    scale = base.suspension_stiffness / probe['suspension_stiffness']  # M / base M
    casing = scale * base.suspended_mass - base.rotor_mass
    if not casing > 0:
        return {}
    return {'casing_mass': casing, 'coupling_stiffness': scale * probe['coupling_stiffness'],
            'impact_mass': scale * probe['impact_mass']}


def noise_weights(spectrum: Spectrum, t: np.ndarray, excitation: Excitation,
                  recorded: np.ndarray) -> np.ndarray:
    """Weights that make the residuals of H equally noisy in every bin (mean 1).

    Noise n_Y, n_X of equal level in the casing's and the baseplate's spectra puts an error
    (n_Y - H n_X) / X into H: its size is proportional to sqrt(1 + |H|^2) / |X|.
    """
    excited = np.abs(spectrum.transform(t, excitation.displacement(t)))
    weights = excited / np.sqrt(1.0 + np.abs(recorded) ** 2)
    return weights / np.mean(weights)


def expected_variance(spectrum: Spectrum, recording: Recording, recorded: np.ndarray,
                      weights: np.ndarray, noise: SensorNoise) -> np.ndarray:
    """Return, per bin, the variance white sensor noise alone gives each part of the residual.

    The transform of white noise of rms s at the recorded stamps has E|n|^2 = P s^2 at every
    bin (P = Spectrum.noise_power: the grid's length N without gaps), so the error
    (n_Y - H n_X) / X of H has the variance P (s_Y^2 + |H|^2 s_X^2) / |X|^2, half of it in
    each part.
    """
    baseplate = np.abs(spectrum.transform(recording.t, recording.baseplate))
    count = spectrum.noise_power(recording.t)
    return (0.5 * count * weights ** 2 * (noise.casing ** 2
                                          + np.abs(recorded) ** 2 * noise.baseplate ** 2)
            / baseplate ** 2)


def weighted_residuals(model_ratios, recorded_ratios, weights):
    difference = (model_ratios - recorded_ratios) * weights
    return np.concatenate((difference.real, difference.imag))
