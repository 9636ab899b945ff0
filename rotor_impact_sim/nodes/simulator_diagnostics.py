"""What the simulator says of its run: the 1-Hz diagnostics of a RunReport, the start-up line.

No ROS here: the simulator node puts the key/value pairs, the level (OK, WARN or ERROR) and the
message into a diagnostic_msgs/DiagnosticStatus. Rates and shares are over the report's period
(the time since the previous report), totals over the run; SI units, said in each key.
"""

from typing import Tuple

from rotor_impact_sim.core.realtime import DIVERGED, FAILED, PAUSED, RUNNING
from rotor_impact_sim.core.run_records import RunReport, RunSettings

OK = 'ok'
WARN = 'warn'
ERROR = 'error'


def diagnostic_values(report: RunReport, gravity_reference_pending: str, refused_commands: int,
                      last_refusal: str, shared_topics: dict) -> dict:
    """Return {key: value} of a report, and of what the node adds to it.

    gravity_reference_pending: the parameter's value (in force from the next reset);
    refused_commands and last_refusal: clearance commands refused so far, and why the last was;
    shared_topics: {topic: [names of the other nodes publishing it]}.
    """
    period, total, latency = report.period, report.total, report.latency
    params, settings = report.params, report.settings
    wall = max(report.period_wall, 1e-9)
    return {
        'state': report.state,
        'sim_time_s': report.sim_time,
        'real_time_factor_requested': settings.real_time_factor,
        'real_time_factor_achieved': period.simulated / wall,
        'integration_capacity': (period.simulated / period.integration_wall
                                 if period.integration_wall > 0 else 0.0),
        'lag_s': report.lag,
        'lag_max_s': report.lag_max,
        'publish_lateness_p99_s': report.lateness_p99,
        'overruns': period.skipped,
        'overruns_total': total.skipped,
        'slips_total': total.slips,
        'slip_time_total_s': total.slip_time,
        'published_ticks': period.published,
        'published_ticks_total': total.published,
        'publish_rate_hz': settings.publish_rate,
        'casing_p2p_m': report.casing_max - report.casing_min,
        'impacts_per_second': (period.impacts / period.simulated if period.simulated > 0
                               else 0.0),
        'impacts_total': total.impacts,
        'upper_clearance_m': params.upper_clearance,
        'lower_clearance_m': params.lower_clearance,
        'excitation_frequency_rad_s': report.excitation_frequency,
        'excitation_profile': report.excitation.kind,
        'gravity_reference': params.gravity_reference,
        'gravity_reference_pending': gravity_reference_pending,
        'refused_clearance_commands': refused_commands,
        'last_refusal': last_refusal,
        'command_latency_count': latency['count'],
        'command_latency_p50_s': latency['p50'],
        'command_latency_p99_s': latency['p99'],
        'command_latency_max_s': latency['max'],
        'command_effect_delay_p99_s': latency['effect_delay_p99'],
        'command_latency_unmatched_total': latency['unmatched_total'],
        'command_latency_count_total': latency['count_total'],
        'command_latency_p99_total_s': latency['p99_total'],
        'command_latency_max_total_s': latency['max_total'],
        'shared_topics': '; '.join(f'{topic}: {", ".join(names)}'
                                   for topic, names in shared_topics.items()),
    }


def diagnostic_status(report: RunReport, shared_topics: dict) -> Tuple[str, str]:
    """Return (level, message) of a report: OK, WARN or ERROR, and what it is about.

    ERROR while diverged or failed; WARN while running behind (ticks skipped or a slip in the
    period), or while other nodes publish the simulator's topics (shared_topics not empty).
    """
    period = report.period
    if report.state in (DIVERGED, FAILED):
        return ERROR, f'{report.state}: {report.reason}'
    if report.state == RUNNING and (period.skipped or period.slips):
        wall = max(report.period_wall, 1e-9)
        return WARN, (f'running behind: {period.skipped} overruns, {period.slips} '
                      f'slips in the last {wall:.1f} s')
    if shared_topics:
        return WARN, f'{report.state} (other nodes publish its topics: see shared_topics)'
    return OK, report.state


def run_description(state: str, settings: RunSettings) -> str:
    """Return the one-line description of a run's state and settings, for the start-up log."""
    state = 'paused until ~/pause is called with false' if state == PAUSED else 'running'
    return (f'{state}: real_time_factor {settings.real_time_factor:g}, publish_rate '
            f'{settings.publish_rate:g} Hz, duration {settings.duration:g} s (0 = until stopped)')
