# Table 1 exactly as printed, k_1 = 1.5e5 N/m. Kept to show the typo: with it the resonance sits at
# sqrt(1.5e5 / 140) = 32.7 rad/s instead of the paper's 102 rad/s. Not a recommended setting.
/**:
  ros__parameters:
    suspension_stiffness: 1.5e+5  # k_1 [N/m], the value as printed in Table 1
