"""Figures of the studies (matplotlib, no display needed). Millimetres on the axes."""

from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use('Agg')
from matplotlib.colors import LogNorm  # noqa: E402  (the backend must be chosen first)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rotor_impact_sim.studies.motion import P2P_GAP_LIMIT, SECTION_TOLERANCE  # noqa: E402
from rotor_impact_sim.studies.output import replace_atomically  # noqa: E402
from rotor_impact_sim.studies.studies import CONVERGENCE_LIMIT  # noqa: E402

if TYPE_CHECKING:
    from rotor_impact_sim.studies.calibration import Calibration

MM = 1e3
UM = 1e6


def _save(fig, path):
    fig.tight_layout()
    with replace_atomically(path) as stream:
        fig.savefig(stream, dpi=110, format='png')
    plt.close(fig)
    return path


def map_figure(result: dict, omega: float, path: Path) -> Path:
    """Casing p2p over clearance x impact mass, with impact occurrence (Figs. 4-6).

    A map with one clearance or one mass is drawn as p2p against the other.
    """
    c = result['clearance'] * MM
    m = result['impact_mass']
    if c.size < 2 or m.size < 2:
        return _map_line_figure(result, omega, path)
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 5.0))
    p2p = result['casing_p2p'] * MM
    shown = p2p[np.isfinite(p2p) & (p2p > 0)]
    norm = LogNorm(shown.min(), shown.max()) if shown.size else None
    image = left.pcolormesh(m, c, p2p, shading='nearest', cmap='viridis', norm=norm)
    bar = fig.colorbar(image, ax=left, label='casing p2p [mm] (log scale)')
    if shown.size:
        steps = np.outer(10.0 ** np.arange(-3, 4), [1, 2, 5]).ravel()
        bar.set_ticks(steps[(steps >= shown.min()) & (steps <= shown.max())])
        bar.set_ticklabels([f'{v:g}' for v in bar.get_ticks()])
        bar.ax.minorticks_off()
    # Each level its own line style, named in the legend: on a grid this coarse most contours
    # are too short for an inline label, which clabel then leaves out.
    styles = {0.5: ':', 1.0: '--', 2.0: '-'}
    levels = [v for v in styles if shown.size and shown.min() < v < shown.max()]
    if levels:
        contours = left.contour(m, c, p2p, levels=levels, colors='w', linewidths=0.9,
                                linestyles=[styles[v] for v in levels])
        left.clabel(contours, fmt='%g mm', fontsize=7)
        for v in levels:
            left.plot([], [], color='k', lw=0.9, ls=styles[v],
                      label=f'{v:g} mm contour (white)' + (' = ground p2p' if v == 2.0 else ''))
    title = f'casing p2p, omega = {omega:g} rad/s'
    if 'relative_change' in result:
        # The cells whose p2p moved by more than the limit when the tolerances were tightened
        # tenfold: chaos or a graze, where the number shown is not converged.
        loose = ~(result['relative_change'] < CONVERGENCE_LIMIT)
        mm_loose, cc_loose = np.meshgrid(m, c)
        left.scatter(mm_loose[loose], cc_loose[loose], marker='x', c='tab:red', s=10,
                     linewidths=0.7, label=f'not converged: p2p moves > {CONVERGENCE_LIMIT:.1%}'
                     f' at tolerances / 10 ({np.count_nonzero(loose)} of {loose.size})')
    if left.get_legend_handles_labels()[0]:
        # Below the axes: inside, a legend hides the top rows, where the inertia damper's best
        # cells are.
        left.legend(loc='upper center', bbox_to_anchor=(0.5, -0.13), fontsize=7, ncol=2)
    left.set(xlabel='impact mass m_t [kg]', ylabel='clearance c_1 = c_2 [mm]', title=title)
    hits = result['window_impacts'] > 0
    mm_grid, cc_grid = np.meshgrid(m, c)
    right.scatter(mm_grid[hits], cc_grid[hits], marker='s', c='tab:red', s=14,
                  label='impacts')
    right.scatter(mm_grid[~hits], cc_grid[~hits], marker='.', c='tab:green', s=14,
                  label='no impacts')
    right.set(xlabel='impact mass m_t [kg]', ylabel='clearance c_1 = c_2 [mm]',
              title='impact occurrence in the window')
    right.legend(loc='upper center', bbox_to_anchor=(0.5, -0.13), fontsize=8, ncol=2)
    return _save(fig, path)


def _map_line_figure(result, omega, path):
    """One row or column of the map: casing p2p against the axis that varies."""
    c = result['clearance'] * MM
    m = result['impact_mass']
    p2p = (result['casing_p2p'] * MM).ravel()
    hits = (result['window_impacts'] > 0).ravel()
    if m.size >= c.size:
        x, xlabel, fixed = m, 'impact mass m_t [kg]', f'c_1 = c_2 = {c[0]:g} mm'
    else:
        x, xlabel, fixed = c, 'clearance c_1 = c_2 [mm]', f'm_t = {m[0]:g} kg'
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(x, p2p, color='k', lw=0.8)
    ax.plot(x[hits], p2p[hits], 's', color='tab:red', ms=4, label='impacts')
    ax.plot(x[~hits], p2p[~hits], 'o', color='tab:green', ms=4, label='no impacts')
    ax.set(xlabel=xlabel, ylabel='casing p2p [mm]', yscale='log',
           title=f'casing p2p, omega = {omega:g} rad/s, {fixed}')
    ax.legend(fontsize=8)
    return _save(fig, path)


def response_figure(result: dict, path: Path, title: str, body: bool = True) -> Path:
    """p2p against omega for each series; dashed: the impact body (Figs. 7-10)."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, label in enumerate(result['labels']):
        line, = ax.plot(result['omega'], result['casing_p2p'][i] * MM, label=f'casing, {label}')
        if body:
            ax.plot(result['omega'], result['body_p2p'][i] * MM, '--', color=line.get_color(),
                    alpha=0.6, label=f'impact body, {label}')
    ax.axhline(2.0, color='k', lw=0.7, ls=':', label='ground p2p (2 mm)')
    ax.set(xlabel='omega [rad/s]', ylabel='p2p [mm]', yscale='log', title=title)
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, path)


def optimal_figure(result: dict, path: Path, title: str) -> Path:
    """Best clearance and its p2p against omega, with the no-stop p2p (Figs. 9-12)."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    w = result['omega']
    top.plot(w, result['no_stop_p2p'] * MM, 'k', label='no stops (inertia damper)')
    top.plot(w, result['best_p2p'] * MM, 'r', label='stops at the optimal clearance')
    top.axhline(2.0, color='k', lw=0.7, ls=':', label='ground p2p (2 mm)')
    top.set(ylabel='casing p2p [mm]', yscale='log', title=title)
    top.legend(fontsize=8)
    impact = result['best_impacts'] > 0
    bottom.plot(w, result['best_clearance'] * MM, 'r.-', lw=0.8)
    bottom.plot(w[~impact], result['best_clearance'][~impact] * MM, 'o', mfc='none',
                color='tab:green', label='no impacts at the optimum')
    bottom.set(xlabel='omega [rad/s]', ylabel='optimal c_1 = c_2 [mm]')
    bottom.legend(fontsize=8)
    return _save(fig, path)


def optimal_pairs_figure(result: dict, path: Path, title: str) -> Path:
    """Plot the chosen (c_1, c_2) against omega and their p2p, beside c_1 = c_2's best."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    w = result['omega']
    finite = np.where(np.isfinite(result['p2p']), result['p2p'], np.inf)
    diagonal = np.einsum('kii->ki', finite)
    top.plot(w, result['no_stop_p2p'] * MM, 'k', label='no stops (inertia damper)')
    top.plot(w, diagonal.min(axis=1) * MM, color='tab:blue', lw=0.8,
             label='best c_1 = c_2 (from rest)')
    top.plot(w, result['best_p2p'] * MM, 'r', label='chosen pair (from rest)')
    top.plot(w, result['best_neighbourhood_worst_p2p'] * MM, 'r:', lw=0.8,
             label='worst of its neighbourhood')
    top.axhline(2.0, color='k', lw=0.7, ls=':', label='ground p2p (2 mm)')
    top.set(ylabel='casing p2p [mm]', yscale='log', title=title)
    top.legend(fontsize=8)
    bottom.plot(w, result['best_upper_clearance'] * MM, 'r.-', lw=0.8, label='c_1 (upper)')
    bottom.plot(w, result['best_lower_clearance'] * MM, 'b.-', lw=0.8, label='c_2 (lower)')
    bottom.set(xlabel='omega [rad/s]', ylabel='clearance [mm]')
    bottom.legend(fontsize=8)
    return _save(fig, path)


def bifurcation_figure(result: dict, path: Path, title: str) -> Path:
    """(Y - Y_t) / c sampled once per period against omega (Figs. 13, 14).

    Below it, the clearance of each omega: where it changes, the branches jump.
    """
    fig, (ax, below) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True,
                                    gridspec_kw={'height_ratios': (3, 1)})
    section = result['normalised']
    omega = np.repeat(result['omega'], section.shape[1])
    ax.plot(omega, section.ravel(), '.', color='k', ms=1.2)
    ax.set(ylabel='(Y - Y_t) / c at t = kT', title=title)
    below.step(result['omega'], result['clearance'] * MM, where='mid', color='tab:blue', lw=0.8)
    below.set(xlabel='omega [rad/s]', ylabel='c_1 = c_2 [mm]')
    return _save(fig, path)


def _gap_spans(ax, result):
    """Shade the gaps of a recording (states it lost) on a time axis; return their count."""
    starts, ends = result.get('gap_start', ()), result.get('gap_end', ())
    for k, (start, end) in enumerate(zip(starts, ends)):
        # An edge, so that a gap of a tick or two still shows at the scale of a whole run.
        ax.axvspan(start, end, facecolor='tab:red', edgecolor='tab:red', alpha=0.35, lw=0.6,
                   label='gap: no states (left out)' if k == 0 else None)
    return len(starts)


def _broken_at_gaps(result, *names):
    """Return the named arrays with NaN put between the states either side of each gap."""
    t = result['t']
    starts = np.asarray(result.get('gap_start', ()))
    at = np.nonzero(np.isin(t[:-1], starts))[0] + 1 if starts.size else np.empty(0, int)
    return [np.insert(np.asarray(result[name], float), at, np.nan) for name in names]


def recorded_figure(result: dict, path: Path, title: str) -> Path:
    """Plot a recorded run: casing p2p over time; portrait, spectrum and section of its end.

    Gaps (stretches the recording lost) are shaded on the time axes and break the portrait;
    no p2p window, spectrum or section point is read across one.
    """
    fig = plt.figure(figsize=(12, 8))
    top = fig.add_subplot(2, 1, 1)
    top.plot(result['window_end'], result['casing_p2p'] * MM, label='p2p of a window')
    gaps = _gap_spans(top, result)
    read = np.isfinite(result['casing_p2p'])
    note = (f"{gaps} gaps, {result['missing_states']} states missing "
            f"({result['missing_share']:.1%}); windows over a gap longer than "
            f'{P2P_GAP_LIMIT:.0%} of a period are left out ({np.count_nonzero(read)} of '
            f'{read.size} windows read)' if gaps else 'no gaps')
    top.set(xlabel='time (stamp) [s]', ylabel='casing p2p over the last 1 s [mm]',
            title=f'{title}\n{note}')
    if gaps:
        top.legend(fontsize=8, loc='upper right')
    _portrait_axes(result, fig.add_subplot(2, 3, 4), fig.add_subplot(2, 3, 5),
                   fig.add_subplot(2, 3, 6), 'end of the run')
    return _save(fig, path)


def _portrait_axes(result, left, middle, right, title):
    relative, rate = _broken_at_gaps(result, 'relative', 'relative_rate')
    left.plot(relative * MM, rate, lw=0.4, color='tab:blue')
    left.plot(result['section'] * MM, result['section_rate'], 'r.', ms=4,
              label='once per period (excitation phase 0)')
    left.set(xlabel='Y - Y_t [mm]', ylabel='d(Y - Y_t)/dt [m/s]', title=title)
    # Below the axes: inside, the legend hides the orbit's top, where the section often lies.
    left.legend(fontsize=7, loc='upper center', bbox_to_anchor=(0.5, -0.17))
    keep = result['frequency'] <= 8 * result['omega']
    if np.any(keep):
        middle.semilogy(result['frequency'][keep], result['amplitude'][keep] * MM, lw=0.7)
    else:
        middle.text(0.5, 0.5, 'no spectrum: no stretch of 16 states\nwithout a gap',
                    ha='center', va='center', transform=middle.transAxes)
    for k in range(1, 9):
        middle.axvline(k * result['omega'], color='k', lw=0.4, ls=':')
    span = result.get('spectrum_span')
    middle.set(xlabel='angular frequency [rad/s] (dotted: k omega)',
               ylabel='amplitude of Y - Y_t [mm]',
               title=f'spectrum, omega = {result["omega"]:.2f} rad/s'
               + (f'\nof the longest {span:.2f} s without a gap' if span is not None else ''))
    middle.title.set_fontsize(9)
    _section_axes(result, right)


def _section_axes(result, ax):
    """Draw the verdict's evidence: each section point against the one k periods before."""
    section = np.asarray(result['section'], float)
    k = int(result['period_count'])
    shift = max(k, 1)
    index = np.arange(shift, section.size)
    change = (section[shift:] - section[:-shift]) * UM
    tolerance = result['section_tolerance'] * UM
    ax.plot(index, change, 'r.', ms=4)
    ax.axhspan(-tolerance, tolerance, color='tab:green', alpha=0.2,
               label=f"+/- {tolerance:.3g} um: {SECTION_TOLERANCE:.0%} of the motion's range "
               f'{result["motion_range"] * MM:.3g} mm')
    ax.axhline(0.0, color='k', lw=0.4)
    ax.legend(fontsize=7, loc='upper right')
    lyapunov = (f'Lyapunov {result["lyapunov"]:.2f} 1/s' if np.isfinite(result['lyapunov'])
                else 'no Lyapunov exponent from a recording')
    spread = result['section_spread']
    ax.set(xlabel='period number n', ylabel=f'section(n) - section(n - {shift}) [um]',
           title=f'{result["verdict"]}: spread {spread * UM:.3g} um\n{lyapunov}')
    ax.title.set_fontsize(9)


def portrait_figure(result: dict, path: Path, title: str) -> Path:
    """Phase portrait of Y - Y_t with Poincare points, its spectrum and the section's evidence.

    Figs. 15-18; the right panel shows what the verdict rests on: how far each section point
    lies from the one a period (k periods) before, against the tolerance.
    """
    fig, (left, middle, right) = plt.subplots(1, 3, figsize=(14, 4.6))
    _portrait_axes(result, left, middle, right, title)
    return _save(fig, path)


def calibration_residuals_figure(result: 'Calibration', path: Path, title: str) -> Path:
    """Draw the residuals of a calibration over frequency, in units of what the noise leaves.

    result: a calibration.Calibration. A model that explains the record leaves a white band
    within about +-3; one that does not leaves structure far outside it.
    """
    count = result.frequency.size
    sigma = np.sqrt(result.noise_variance)
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.2), sharex=True)
    for axis, part, name in zip(axes, (result.residuals[:count], result.residuals[count:]),
                                ('real', 'imaginary')):
        axis.plot(result.frequency, part / sigma, lw=0.6, color='tab:blue')
        axis.axhspan(-3, 3, color='tab:green', alpha=0.15, label='+-3 noise sigma')
        axis.set(ylabel=f'{name} part / sigma')
        axis.grid(alpha=0.3)
    axes[0].legend(loc='upper right')
    axes[0].set_title(title, fontsize=9)
    verdict = result.verdict
    axes[1].set(xlabel='omega [rad/s]')
    axes[1].text(0.01, 0.04, ('explains' if verdict.explains else 'does NOT explain')
                 + f": rms x{verdict.residual_ratio:.3g} the noise's, Ljung-Box p = "
                 f'{verdict.whiteness_p:.2g}', transform=axes[1].transAxes, fontsize=8)
    return _save(fig, path)
