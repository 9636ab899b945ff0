# Defaults of the controller node (rotor_impact_sim/nodes/controller.py), SI units. The node's
# built-in defaults are the same values (a test checks it). '/**' applies to the node under any
# name or namespace; the launch file and rotor-impact-twin give the controller this file.
/**:
  ros__parameters:
    mode: schedule                # schedule | extremum_seeking | fixed | inertia
    schedule_file: ''             # '' = the shipped config/clearance_schedule.yaml
    learned_schedule_file: ''     # '' = pairs learnt at steady speeds kept for this run only
    schedule_policy: file         # the schedule file's own 'policy'; or cliff_aware | linear
    fixed_clearance: 0.006        # [m] in mode fixed
    inertia_clearance: 0.05       # [m] in mode inertia: the body never reaches a stop
    safe_clearance: 0.02          # [m] commanded after watchdog.timeout without states
    min_clearance: 0.001          # [m] actuator limits
    max_clearance: 0.05           # [m] (keep <= the simulator's max_clearance)
    max_rate: 0.02                # [m/s] largest rate of change of the clearance
    deadband: 0.0002              # [m] hysteresis: smaller target changes are not taken up
    control_period: 0.01          # [s] of simulated time between control updates
    omega_hysteresis: 0.5         # [rad/s] schedule mode: omega used moves only this far off
    schedule_adaptation: omega_shift  # omega_shift | off: schedule read at omega - resonance shift
    feedback_window: 1.0          # [s] window of the casing p2p in diagnostics
    command_repeat_period: 1.0    # [s] wall clock between repeats of an unchanged command
    command_every_update: false   # true: a command at every control update (latency benchmark)
    estimator:
      half_periods: 4             # zero-crossing half-periods averaged (even)
      hysteresis: 0.1             # fraction of the amplitude a crossing must pass
      min_amplitude: 1.0e-5       # [m] no estimate below this baseplate amplitude
      step_threshold: 0.1         # a period this far off is a step of omega at once; 0 = off
    extremum_seeking:
      initial_clearance: 0.006    # [m] center at start-up if there is no scan
      scan_from: 0.008            # [m] the opening scan: from here down to min_clearance,
      scan_step: 0.001            # [m] every scan_step (0 = no scan); seeks from the best
      amplitude: 0.0005           # [m] perturbation: center +/- this
      half_period: 1.0            # [s] at each side of the perturbation
      window: 0.5                 # [s] casing p2p window read at the end of each half
      step: 0.001                 # [m] largest move of the center per half period
    adaptation:
      time_constant: 2.0          # [s] low-pass of the resonance shift estimate
      max_shift: 10.0             # [rad/s] largest shift of the schedule's omega axis
      deadzone: 1.5               # [rad/s] a smaller estimate is not applied
      omega_band: 2.0             # [rad/s] p2p windows count only if omega stayed this close
    refinement:                   # schedule mode, at a steady omega (control/refine.py)
      mode: 'off'                 # 'off' | search: look around the scheduled pair, keep the best
      settle_time: 20.0           # [s] omega steady and the stops at the schedule first
      omega_band: 1.0             # [rad/s] omega leaving it ends the search
      step: 0.001                 # [m] first probe step of each stop
      min_step: 0.0005            # [m] the step halves after a failed round; below: converged
      transient: 0.5              # [s] wait after the stops reach a probe
      window: 2.0                 # [s] casing p2p window of a probe
      margin: 0.03                # a probe must be this fraction below the best
      lost_ratio: 1.3             # best pair above this x its p2p and the schedule's: violent
      max_escapes: 3              # escapes per visit; after the last one the best is held
    watchdog:
      hold_after: 0.1             # [s] wall clock without states: holding
      timeout: 1.0                # [s] wall clock without states: safe_clearance
