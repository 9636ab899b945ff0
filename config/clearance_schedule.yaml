# Written by `analyze optimal --independent-stops` for omega 60-190 rad/s and 20 clearances per stop, 0.001-0.02 m, --robust-to suspension_stiffness=0.9, --robust-to suspension_stiffness=1.1, --robust-to coupling_stiffness=0.85, --robust-to coupling_stiffness=1.15, --robust-to impact_mass=0.85, --robust-to impact_mass=1.15, --robust-to suspension_damping=2.
description: 'Clearances c_1 (upper) and c_2 (lower) [m] for each excitation frequency
  omega [rad/s], the stops set independently: per omega the pair whose neighbourhood
  (+/- neighbourhood grid steps in c_1 and c_2) has the least worst mean casing p2p
  over the model below and 7 variants of it (selection: robust_to), joined over omega
  by the path of least p2p + change_penalty x clearance moved; p2p over the window
  below, from rest; each entry''s p2p and impacts are the model''s.'
units:
  omega: rad/s
  upper_clearance: m
  lower_clearance: m
  casing_p2p: m
  change_penalty: m p2p per m moved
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
policy: linear
selection:
  neighbourhood: 1
  change_penalty: 1.0
  robust_to:
  - suspension_stiffness: 0.9
  - suspension_stiffness: 1.1
  - coupling_stiffness: 0.85
  - coupling_stiffness: 1.15
  - impact_mass: 0.85
  - impact_mass: 1.15
  - suspension_damping: 2.0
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
  upper_clearance: 0.010000000000000002
  lower_clearance: 0.017
  casing_p2p: 0.001811140991478961
  neighbourhood_worst_casing_p2p: 0.0027790374674874514
  impacts_in_window: 0
  no_stop_casing_p2p: 0.001811140991478961
- omega: 62.0
  upper_clearance: 0.010000000000000002
  lower_clearance: 0.017
  casing_p2p: 0.0021242163046378045
  neighbourhood_worst_casing_p2p: 0.0030405218441487175
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0021242163046378045
- omega: 64.0
  upper_clearance: 0.010000000000000002
  lower_clearance: 0.017
  casing_p2p: 0.002349736313074154
  neighbourhood_worst_casing_p2p: 0.0027044345944289266
  impacts_in_window: 0
  no_stop_casing_p2p: 0.002349736313074154
- omega: 66.0
  upper_clearance: 0.009000000000000001
  lower_clearance: 0.017
  casing_p2p: 0.0025347753171503715
  neighbourhood_worst_casing_p2p: 0.002475674343172776
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0025347753171503715
- omega: 68.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.002713114250525113
  neighbourhood_worst_casing_p2p: 0.002670733103697687
  impacts_in_window: 0
  no_stop_casing_p2p: 0.002713114250525113
- omega: 70.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.002886173111995978
  neighbourhood_worst_casing_p2p: 0.002854321856670956
  impacts_in_window: 0
  no_stop_casing_p2p: 0.002886173111995978
- omega: 72.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.0030607535884887562
  neighbourhood_worst_casing_p2p: 0.0030363328908786505
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0030607535884887562
- omega: 74.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.003245510510068499
  neighbourhood_worst_casing_p2p: 0.003226926962298258
  impacts_in_window: 0
  no_stop_casing_p2p: 0.003245510510068499
- omega: 76.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.0034450056012037
  neighbourhood_worst_casing_p2p: 0.003429991922085698
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0034450056012037
- omega: 78.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.003664331761880101
  neighbourhood_worst_casing_p2p: 0.0036521433818971667
  impacts_in_window: 0
  no_stop_casing_p2p: 0.003664331761880101
- omega: 80.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.003909307028572517
  neighbourhood_worst_casing_p2p: 0.0038995837759329697
  impacts_in_window: 0
  no_stop_casing_p2p: 0.003909307028572517
- omega: 82.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.0041872378302923825
  neighbourhood_worst_casing_p2p: 0.00418018459671915
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0041872378302923825
- omega: 84.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.004506842634014589
  neighbourhood_worst_casing_p2p: 0.0045025095861474275
  impacts_in_window: 0
  no_stop_casing_p2p: 0.004506842634014589
- omega: 86.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.004880330463286007
  neighbourhood_worst_casing_p2p: 0.004878382556705127
  impacts_in_window: 0
  no_stop_casing_p2p: 0.004880330463286007
- omega: 88.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.005321335698099376
  neighbourhood_worst_casing_p2p: 0.00532267773680325
  impacts_in_window: 0
  no_stop_casing_p2p: 0.005321335698099376
- omega: 90.0
  upper_clearance: 0.008
  lower_clearance: 0.017
  casing_p2p: 0.00585140521875252
  neighbourhood_worst_casing_p2p: 0.005857170055937323
  impacts_in_window: 0
  no_stop_casing_p2p: 0.00585140521875252
- omega: 92.0
  upper_clearance: 0.007
  lower_clearance: 0.017
  casing_p2p: 0.006500116243689251
  neighbourhood_worst_casing_p2p: 0.0065112354764646175
  impacts_in_window: 0
  no_stop_casing_p2p: 0.006500116243689251
- omega: 94.0
  upper_clearance: 0.004
  lower_clearance: 0.017
  casing_p2p: 0.0021415217153485694
  neighbourhood_worst_casing_p2p: 0.005679879096817667
  impacts_in_window: 30
  no_stop_casing_p2p: 0.007309108063898043
- omega: 96.0
  upper_clearance: 0.003
  lower_clearance: 0.017
  casing_p2p: 0.0013295619958975254
  neighbourhood_worst_casing_p2p: 0.0037154676812383007
  impacts_in_window: 31
  no_stop_casing_p2p: 0.00833756311711898
- omega: 98.0
  upper_clearance: 0.001
  lower_clearance: 0.017
  casing_p2p: 0.0031598623043428403
  neighbourhood_worst_casing_p2p: 0.003427440730387388
  impacts_in_window: 31
  no_stop_casing_p2p: 0.00967157635554515
- omega: 100.0
  upper_clearance: 0.001
  lower_clearance: 0.017
  casing_p2p: 0.0022782740567431244
  neighbourhood_worst_casing_p2p: 0.0026559032347597392
  impacts_in_window: 32
  no_stop_casing_p2p: 0.01142177247158217
- omega: 102.0
  upper_clearance: 0.001
  lower_clearance: 0.017
  casing_p2p: 0.0016488994232654857
  neighbourhood_worst_casing_p2p: 0.0021473097528996446
  impacts_in_window: 32
  no_stop_casing_p2p: 0.013682646367158494
- omega: 104.0
  upper_clearance: 0.001
  lower_clearance: 0.017
  casing_p2p: 0.001202026939339258
  neighbourhood_worst_casing_p2p: 0.0021599976204838903
  impacts_in_window: 33
  no_stop_casing_p2p: 0.016321941975385175
- omega: 106.0
  upper_clearance: 0.001
  lower_clearance: 0.017
  casing_p2p: 0.0012164233941114417
  neighbourhood_worst_casing_p2p: 0.002424298760820587
  impacts_in_window: 33
  no_stop_casing_p2p: 0.01844724309037757
- omega: 108.0
  upper_clearance: 0.001
  lower_clearance: 0.017
  casing_p2p: 0.001477706185438858
  neighbourhood_worst_casing_p2p: 0.0027979994815813015
  impacts_in_window: 35
  no_stop_casing_p2p: 0.018461130958893367
- omega: 110.0
  upper_clearance: 0.001
  lower_clearance: 0.017
  casing_p2p: 0.0018226946046873398
  neighbourhood_worst_casing_p2p: 0.0036246861463247217
  impacts_in_window: 35
  no_stop_casing_p2p: 0.016266923725592176
- omega: 112.0
  upper_clearance: 0.001
  lower_clearance: 0.017
  casing_p2p: 0.0022554673626707547
  neighbourhood_worst_casing_p2p: 0.004268491380724755
  impacts_in_window: 36
  no_stop_casing_p2p: 0.013468522261050726
- omega: 114.0
  upper_clearance: 0.001
  lower_clearance: 0.004
  casing_p2p: 0.0026848200457150317
  neighbourhood_worst_casing_p2p: 0.0035759117548530965
  impacts_in_window: 73
  no_stop_casing_p2p: 0.011060411422903423
- omega: 116.0
  upper_clearance: 0.001
  lower_clearance: 0.004
  casing_p2p: 0.0022235638899813777
  neighbourhood_worst_casing_p2p: 0.00296394481197594
  impacts_in_window: 73
  no_stop_casing_p2p: 0.009203915468517832
- omega: 118.0
  upper_clearance: 0.001
  lower_clearance: 0.003
  casing_p2p: 0.002521464698474682
  neighbourhood_worst_casing_p2p: 0.003222468450133132
  impacts_in_window: 76
  no_stop_casing_p2p: 0.007798150310772287
- omega: 120.0
  upper_clearance: 0.001
  lower_clearance: 0.003
  casing_p2p: 0.0021309962538162597
  neighbourhood_worst_casing_p2p: 0.0028538500730422465
  impacts_in_window: 76
  no_stop_casing_p2p: 0.006721320403128904
- omega: 122.0
  upper_clearance: 0.001
  lower_clearance: 0.003
  casing_p2p: 0.001842329360080539
  neighbourhood_worst_casing_p2p: 0.0024843751533692713
  impacts_in_window: 77
  no_stop_casing_p2p: 0.005880155830779029
- omega: 124.0
  upper_clearance: 0.001
  lower_clearance: 0.003
  casing_p2p: 0.0016216251308631645
  neighbourhood_worst_casing_p2p: 0.0022695669081048775
  impacts_in_window: 79
  no_stop_casing_p2p: 0.005209569014546285
- omega: 126.0
  upper_clearance: 0.001
  lower_clearance: 0.003
  casing_p2p: 0.0014640430079016415
  neighbourhood_worst_casing_p2p: 0.002212657479307269
  impacts_in_window: 80
  no_stop_casing_p2p: 0.004664737930246767
- omega: 128.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0016989793037101005
  neighbourhood_worst_casing_p2p: 0.002185595711728294
  impacts_in_window: 82
  no_stop_casing_p2p: 0.004214844120610441
- omega: 130.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0015098563937131718
  neighbourhood_worst_casing_p2p: 0.002112587315340109
  impacts_in_window: 83
  no_stop_casing_p2p: 0.0038377163269940496
- omega: 132.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0013651146806599316
  neighbourhood_worst_casing_p2p: 0.0020082884848954107
  impacts_in_window: 84
  no_stop_casing_p2p: 0.0035175454796090907
- omega: 134.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0012600820584616939
  neighbourhood_worst_casing_p2p: 0.002356628981868707
  impacts_in_window: 86
  no_stop_casing_p2p: 0.0032425674601842228
- omega: 136.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0011665401410122411
  neighbourhood_worst_casing_p2p: 0.0026909489955393583
  impacts_in_window: 87
  no_stop_casing_p2p: 0.0030040191304648804
- omega: 138.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0010825952251271817
  neighbourhood_worst_casing_p2p: 0.002506501131843884
  impacts_in_window: 87
  no_stop_casing_p2p: 0.002795366624265276
- omega: 140.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0010071801450701814
  neighbourhood_worst_casing_p2p: 0.002624803826403452
  impacts_in_window: 89
  no_stop_casing_p2p: 0.0026113904026545502
- omega: 142.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0027435708625975757
  neighbourhood_worst_casing_p2p: 0.00246046321066027
  impacts_in_window: 45
  no_stop_casing_p2p: 0.0024480723363646774
- omega: 144.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0008766954536146737
  neighbourhood_worst_casing_p2p: 0.002313741424465568
  impacts_in_window: 91
  no_stop_casing_p2p: 0.0023022109067467275
- omega: 146.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0008200230187553942
  neighbourhood_worst_casing_p2p: 0.0021819787135185804
  impacts_in_window: 93
  no_stop_casing_p2p: 0.0021711838356463075
- omega: 148.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0007681368394207982
  neighbourhood_worst_casing_p2p: 0.0020629871636953278
  impacts_in_window: 94
  no_stop_casing_p2p: 0.0020527860156621513
- omega: 150.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0007205419181386739
  neighbourhood_worst_casing_p2p: 0.001955018842994917
  impacts_in_window: 96
  no_stop_casing_p2p: 0.0019453149372454645
- omega: 152.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0006769719066299191
  neighbourhood_worst_casing_p2p: 0.0018567786611271135
  impacts_in_window: 97
  no_stop_casing_p2p: 0.0018474395474468474
- omega: 154.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0006368803687946894
  neighbourhood_worst_casing_p2p: 0.0017669634790025985
  impacts_in_window: 98
  no_stop_casing_p2p: 0.001758015932056184
- omega: 156.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0016759505492388131
  neighbourhood_worst_casing_p2p: 0.0016845369724174043
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0016759505492388131
- omega: 158.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0016003852879824933
  neighbourhood_worst_casing_p2p: 0.001608658992013453
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0016003852879824933
- omega: 160.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0015305820703303058
  neighbourhood_worst_casing_p2p: 0.0015621494416357142
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0015305820703303058
- omega: 162.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.001465890315660213
  neighbourhood_worst_casing_p2p: 0.0014735912728161017
  impacts_in_window: 0
  no_stop_casing_p2p: 0.001465890315660213
- omega: 164.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0014058580266742894
  neighbourhood_worst_casing_p2p: 0.001413328563534258
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0014058580266742894
- omega: 166.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0013499853464750936
  neighbourhood_worst_casing_p2p: 0.0013572946201387429
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0013499853464750936
- omega: 168.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0012978983164604041
  neighbourhood_worst_casing_p2p: 0.0013050095521855954
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0012978983164604041
- omega: 170.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0012492304187181266
  neighbourhood_worst_casing_p2p: 0.0012561714687126715
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0012492304187181266
- omega: 172.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0012035964556651477
  neighbourhood_worst_casing_p2p: 0.0012103887566597442
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0012035964556651477
- omega: 174.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0011607040801304529
  neighbourhood_worst_casing_p2p: 0.001167372721779542
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0011607040801304529
- omega: 176.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0011203892611202535
  neighbourhood_worst_casing_p2p: 0.0011269671499664611
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0011203892611202535
- omega: 178.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.001082487127015182
  neighbourhood_worst_casing_p2p: 0.0010889756373441424
  impacts_in_window: 0
  no_stop_casing_p2p: 0.001082487127015182
- omega: 180.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.001046717333229833
  neighbourhood_worst_casing_p2p: 0.0010531024315903735
  impacts_in_window: 0
  no_stop_casing_p2p: 0.001046717333229833
- omega: 182.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0010130140192005119
  neighbourhood_worst_casing_p2p: 0.0010192657639400322
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0010130140192005119
- omega: 184.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0009810819182849467
  neighbourhood_worst_casing_p2p: 0.000987226454588259
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0009810819182849467
- omega: 186.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0009507800444853441
  neighbourhood_worst_casing_p2p: 0.0009568277572680372
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0009507800444853441
- omega: 188.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0009220552103954898
  neighbourhood_worst_casing_p2p: 0.0009279871706516964
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0009220552103954898
- omega: 190.0
  upper_clearance: 0.001
  lower_clearance: 0.002
  casing_p2p: 0.0008948323671591218
  neighbourhood_worst_casing_p2p: 0.0009007097552277295
  impacts_in_window: 0
  no_stop_casing_p2p: 0.0008948323671591218
