# The run to record for `analyze calibrate` (docs/calibration.md): the paper's machine with
# omega ramped through both resonances (55 and 107 rad/s) in 60 s, half the paper's ground
# amplitude and both stops at the largest clearance the simulator takes, so that the tuned
# body swings freely (at most about 33 mm) and never strikes a stop. Record it from the start,
# with the clearances left alone:
#   rotor-impact-twin --params config/calibration_run.yaml --duration 60 --bag calibration_run --no-controller
# SI units throughout; everything not named here is config/params.yaml's.
/**:
  ros__parameters:
    excitation_amplitude: 0.0005  # A   [m]
    upper_clearance: 0.05         # c_1 [m]  (= max_clearance)
    lower_clearance: 0.05         # c_2 [m]
    excitation_profile: ramp
    excitation_profile_times: [0.0, 60.0]           # [s] from the start
    excitation_profile_frequencies: [30.0, 160.0]   # [rad/s]
