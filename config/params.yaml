# Defaults of the simulator node = the paper's case (MODEL.md): Table 1 with k_1 = 1.5e6 N/m,
# m_t = 25 kg, b_t = 0, omega = 100 rad/s, c_1 = c_2 = 6 mm. SI units throughout.
# The node's built-in defaults are the same values (a test checks it), so `ros2 run` alone
# runs this case. '/**' applies to the node under any name or namespace.
/**:
  ros__parameters:
    casing_mass: 100.0            # m     [kg]
    rotor_mass: 40.0              # m_R   [kg]
    impact_mass: 25.0             # m_t   [kg]
    suspension_stiffness: 1.5e+6  # k_1   [N/m]  (Table 1's 1.5e5 is a typo, see README)
    rotor_inertia: 5.0            # J_RT  [kg m^2]
    suspension_damping: 1500.0    # b     [N s/m]
    coupling_stiffness: 80000.0   # k_t   [N/m]
    coupling_damping: 0.0         # b_t   [N s/m]
    eccentricity: 0.002           # e_T   [m]
    motor_torque: 100.0           # M_Z   [N m]
    motor_slope: 8.0              # k_M   [N m s/rad]
    excitation_rise_rate: 1.0     # alpha [1/s]
    excitation_frequency: 100.0   # omega [rad/s], while excitation_profile is 'constant'
    excitation_amplitude: 0.001   # A     [m]
    contact_stiffness: 4.0e+7     # k_c   [N/m]
    contact_damping: 3000.0       # b_c   [N s/m]
    upper_clearance: 0.006        # c_1   [m]
    lower_clearance: 0.006        # c_2   [m]
    gravity_reference: equilibrium  # or 'absolute' (equations as printed)
    real_time_factor: 1.0         # 0 = as fast as possible
    publish_rate: 1000.0          # [Hz]
    publish_clock: false
    publish_joint_states: false   # true: also all four joints on joint_states at every tick
    start_paused: false           # true: no states until ~/pause false (rotor-impact-twin does it)
    duration: 0.0                 # [s] of simulated time, 0 = until stopped
    max_clearance: 0.05           # [m] largest clearance a command may ask for
    scene_rate: 30.0              # [Hz] scene/markers, the 3D scene; 0 = none
    excitation_profile: constant  # or ramp, step, points (README: simulator parameters)
    excitation_profile_times: [0.0, 60.0]          # [s] from when the profile takes effect
    excitation_profile_frequencies: [90.0, 160.0]  # [rad/s]; this pair: a 60-s ramp 90 -> 160
