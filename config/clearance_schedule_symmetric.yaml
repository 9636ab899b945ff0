# Written by `analyze reproduce` (analyze optimal) for the default parameters.
description: Clearance c_1 = c_2 [m] of least casing p2p [m] for each excitation frequency
  omega [rad/s]; p2p over the window below, from rest.
units:
  omega: rad/s
  clearance: m
  casing_p2p: m
parameters:
  casing_mass: 100.0
  rotor_mass: 40.0
  impact_mass: 25.0
  suspension_stiffness: 1500000.0
  rotor_inertia: 5.0
  suspension_damping: 1500.0
  coupling_stiffness: 80000.0
  coupling_damping: 0.0
  eccentricity: 0.002
  motor_torque: 100.0
  motor_slope: 8.0
  excitation_rise_rate: 1.0
  excitation_frequency: 100.0
  excitation_amplitude: 0.001
  contact_stiffness: 40000000.0
  contact_damping: 3000.0
  upper_clearance: 0.006
  lower_clearance: 0.006
  gravity_reference: equilibrium
settings:
  t_end: 10.0
  window:
  - 8.0
  - 10.0
  rtol: 1.0e-06
  atol: 1.0e-09
policy: cliff_aware
clearances_tried:
- 0.001
- 0.002
- 0.003
- 0.004
- 0.005
- 0.006
- 0.007
- 0.008
- 0.009000000000000001
- 0.010000000000000002
- 0.011
- 0.012
- 0.013000000000000001
- 0.014000000000000002
- 0.015
- 0.016
- 0.017
- 0.018000000000000002
- 0.019000000000000003
- 0.02
schedule:
- omega: 60.0
  clearance: 0.009000000000000001
  casing_p2p: 0.001811140991478961
  impacts_in_window: 0
  no_stop_casing_p2p: 0.001811140991478961
- omega: 62.0
  clearance: 0.007
  casing_p2p: 0.0021242163046378045
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0021242163046378045
- omega: 64.0
  clearance: 0.006
  casing_p2p: 0.002349736313074154
  impacts_in_window: 0
  no_stop_casing_p2p: 0.002349736313074154
- omega: 66.0
  clearance: 0.005
  casing_p2p: 0.0025347753171503715
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0025347753171503715
- omega: 68.0
  clearance: 0.005
  casing_p2p: 0.002713114250525113
  impacts_in_window: 0
  no_stop_casing_p2p: 0.002713114250525113
- omega: 70.0
  clearance: 0.005
  casing_p2p: 0.002886173111995978
  impacts_in_window: 0
  no_stop_casing_p2p: 0.002886173111995978
- omega: 72.0
  clearance: 0.005
  casing_p2p: 0.0030607535884887562
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0030607535884887562
- omega: 74.0
  clearance: 0.004
  casing_p2p: 0.003245510510068499
  impacts_in_window: 0
  no_stop_casing_p2p: 0.003245510510068499
- omega: 76.0
  clearance: 0.004
  casing_p2p: 0.0034450056012037
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0034450056012037
- omega: 78.0
  clearance: 0.004
  casing_p2p: 0.003664331761880101
  impacts_in_window: 0
  no_stop_casing_p2p: 0.003664331761880101
- omega: 80.0
  clearance: 0.004
  casing_p2p: 0.003909307028572517
  impacts_in_window: 0
  no_stop_casing_p2p: 0.003909307028572517
- omega: 82.0
  clearance: 0.004
  casing_p2p: 0.0041872378302923825
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0041872378302923825
- omega: 84.0
  clearance: 0.005
  casing_p2p: 0.004506842634014589
  impacts_in_window: 0
  no_stop_casing_p2p: 0.004506842634014589
- omega: 86.0
  clearance: 0.005
  casing_p2p: 0.004880330463286007
  impacts_in_window: 0
  no_stop_casing_p2p: 0.004880330463286007
- omega: 88.0
  clearance: 0.005
  casing_p2p: 0.005321335698099376
  impacts_in_window: 0
  no_stop_casing_p2p: 0.005321335698099376
- omega: 90.0
  clearance: 0.005
  casing_p2p: 0.00585140521875252
  impacts_in_window: 0
  no_stop_casing_p2p: 0.00585140521875252
- omega: 92.0
  clearance: 0.006
  casing_p2p: 0.006500116243689251
  impacts_in_window: 0
  no_stop_casing_p2p: 0.006500116243689251
- omega: 94.0
  clearance: 0.006
  casing_p2p: 0.007309108063898043
  impacts_in_window: 0
  no_stop_casing_p2p: 0.007309108063898043
- omega: 96.0
  clearance: 0.007
  casing_p2p: 0.00833756311711898
  impacts_in_window: 0
  no_stop_casing_p2p: 0.00833756311711898
- omega: 98.0
  clearance: 0.007
  casing_p2p: 0.0014365018216460775
  impacts_in_window: 62
  no_stop_casing_p2p: 0.00967157635554515
- omega: 100.0
  clearance: 0.006
  casing_p2p: 0.0022217118866843955
  impacts_in_window: 63
  no_stop_casing_p2p: 0.01142177247158217
- omega: 102.0
  clearance: 0.006
  casing_p2p: 0.0011416322662377658
  impacts_in_window: 65
  no_stop_casing_p2p: 0.013682646367158494
- omega: 104.0
  clearance: 0.006
  casing_p2p: 0.0006698537756266994
  impacts_in_window: 66
  no_stop_casing_p2p: 0.016321941975385175
- omega: 106.0
  clearance: 0.006
  casing_p2p: 0.00048275654672763553
  impacts_in_window: 67
  no_stop_casing_p2p: 0.01844724309037757
- omega: 108.0
  clearance: 0.005
  casing_p2p: 0.0011086872747534103
  impacts_in_window: 69
  no_stop_casing_p2p: 0.018461130958893367
- omega: 110.0
  clearance: 0.005
  casing_p2p: 0.0008378939151169752
  impacts_in_window: 70
  no_stop_casing_p2p: 0.016266923725592176
- omega: 112.0
  clearance: 0.005
  casing_p2p: 0.0006576565620577588
  impacts_in_window: 72
  no_stop_casing_p2p: 0.013468522261050726
- omega: 114.0
  clearance: 0.004
  casing_p2p: 0.0011828803600589847
  impacts_in_window: 73
  no_stop_casing_p2p: 0.011060411422903423
- omega: 116.0
  clearance: 0.004
  casing_p2p: 0.0009845511423472754
  impacts_in_window: 74
  no_stop_casing_p2p: 0.009203915468517832
- omega: 118.0
  clearance: 0.004
  casing_p2p: 0.0008300943003971308
  impacts_in_window: 75
  no_stop_casing_p2p: 0.007798150310772287
- omega: 120.0
  clearance: 0.004
  casing_p2p: 0.0007091879479818383
  impacts_in_window: 76
  no_stop_casing_p2p: 0.006721320403128904
- omega: 122.0
  clearance: 0.003
  casing_p2p: 0.0011408881053931324
  impacts_in_window: 77
  no_stop_casing_p2p: 0.005880155830779029
- omega: 124.0
  clearance: 0.003
  casing_p2p: 0.0010066271959055504
  impacts_in_window: 79
  no_stop_casing_p2p: 0.005209569014546285
- omega: 126.0
  clearance: 0.002
  casing_p2p: 0.0014520484481336873
  impacts_in_window: 80
  no_stop_casing_p2p: 0.004664737930246767
- omega: 128.0
  clearance: 0.002
  casing_p2p: 0.001318161784775063
  impacts_in_window: 82
  no_stop_casing_p2p: 0.004214844120610441
- omega: 130.0
  clearance: 0.002
  casing_p2p: 0.00120084872294296
  impacts_in_window: 83
  no_stop_casing_p2p: 0.0038377163269940496
- omega: 132.0
  clearance: 0.002
  casing_p2p: 0.0010975652849761685
  impacts_in_window: 84
  no_stop_casing_p2p: 0.0035175454796090907
- omega: 134.0
  clearance: 0.001
  casing_p2p: 0.0017793808297599668
  impacts_in_window: 86
  no_stop_casing_p2p: 0.0032425674601842228
- omega: 136.0
  clearance: 0.001
  casing_p2p: 0.001618454654816621
  impacts_in_window: 86
  no_stop_casing_p2p: 0.0030040191304648804
- omega: 138.0
  clearance: 0.001
  casing_p2p: 0.0014710855106169188
  impacts_in_window: 88
  no_stop_casing_p2p: 0.002795366624265276
- omega: 140.0
  clearance: 0.001
  casing_p2p: 0.0013313659397562235
  impacts_in_window: 89
  no_stop_casing_p2p: 0.0026113904026545502
- omega: 142.0
  clearance: 0.001
  casing_p2p: 0.0011679910731321361
  impacts_in_window: 90
  no_stop_casing_p2p: 0.0024480723363646774
- omega: 144.0
  clearance: 0.001
  casing_p2p: 0.0010978681145757674
  impacts_in_window: 91
  no_stop_casing_p2p: 0.0023022109067467275
- omega: 146.0
  clearance: 0.001
  casing_p2p: 0.0010340752543154302
  impacts_in_window: 93
  no_stop_casing_p2p: 0.0021711838356463075
- omega: 148.0
  clearance: 0.001
  casing_p2p: 0.0009754290346894467
  impacts_in_window: 94
  no_stop_casing_p2p: 0.0020527860156621513
- omega: 150.0
  clearance: 0.001
  casing_p2p: 0.001414394088399092
  impacts_in_window: 95
  no_stop_casing_p2p: 0.0019453149372454645
- omega: 152.0
  clearance: 0.001
  casing_p2p: 0.0008714386611338591
  impacts_in_window: 97
  no_stop_casing_p2p: 0.0018474395474468474
- omega: 154.0
  clearance: 0.001
  casing_p2p: 0.0012204731815626169
  impacts_in_window: 98
  no_stop_casing_p2p: 0.001758015932056184
- omega: 156.0
  clearance: 0.001
  casing_p2p: 0.0016759505492388131
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0016759505492388131
- omega: 158.0
  clearance: 0.001
  casing_p2p: 0.0016003852879824933
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0016003852879824933
- omega: 160.0
  clearance: 0.001
  casing_p2p: 0.0015305820703303058
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0015305820703303058
- omega: 162.0
  clearance: 0.001
  casing_p2p: 0.001465890315660213
  impacts_in_window: 0
  no_stop_casing_p2p: 0.001465890315660213
- omega: 164.0
  clearance: 0.001
  casing_p2p: 0.0014058580266742894
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0014058580266742894
- omega: 166.0
  clearance: 0.001
  casing_p2p: 0.0013499853464750936
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0013499853464750936
- omega: 168.0
  clearance: 0.001
  casing_p2p: 0.0012978983164604041
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0012978983164604041
- omega: 170.0
  clearance: 0.001
  casing_p2p: 0.0012492304187181266
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0012492304187181266
- omega: 172.0
  clearance: 0.001
  casing_p2p: 0.0012035964556651477
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0012035964556651477
- omega: 174.0
  clearance: 0.001
  casing_p2p: 0.0011607040801304529
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0011607040801304529
- omega: 176.0
  clearance: 0.001
  casing_p2p: 0.0011203892611202535
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0011203892611202535
- omega: 178.0
  clearance: 0.001
  casing_p2p: 0.001082487127015182
  impacts_in_window: 0
  no_stop_casing_p2p: 0.001082487127015182
- omega: 180.0
  clearance: 0.001
  casing_p2p: 0.001046717333229833
  impacts_in_window: 0
  no_stop_casing_p2p: 0.001046717333229833
- omega: 182.0
  clearance: 0.001
  casing_p2p: 0.0010130140192005119
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0010130140192005119
- omega: 184.0
  clearance: 0.001
  casing_p2p: 0.0009810819182849467
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0009810819182849467
- omega: 186.0
  clearance: 0.001
  casing_p2p: 0.0009507800444853441
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0009507800444853441
- omega: 188.0
  clearance: 0.001
  casing_p2p: 0.0009220552103954898
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0009220552103954898
- omega: 190.0
  clearance: 0.001
  casing_p2p: 0.0008948323671591218
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0008948323671591218
