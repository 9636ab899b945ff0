"""rotor_impact_sim: digital twin of an unbalanced rotor on a vibrating floor, impact damper."""
