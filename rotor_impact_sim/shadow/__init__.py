"""The shadow: the twin run beside a real machine, following its measurements. ROS-free.

May import: core/, control/. Must not import: rclpy, or any folder but core/ and control/.

- observer: the estimator, the twin's own compiled integrator (impacts included) driven by
  the measured baseplate motion and rotor, with a fixed Kalman gain pulling its casing and
  impact-body state towards the measured casing displacement;
- baseplate: the tracker of the measured ground motion the observer drives the model with;
- detector: a CUSUM on the whitened innovation's variance, its threshold from a stated mean
  time between false alarms;
- attribution: which parameter most likely changed, and its new value, by regressing the
  innovations on their sensitivities to each candidate, computed with the same integrator;
- tracker: the Shadow class a node calls per sample (feed measurements; read the
  prediction, the innovation and the status);
- follower: states given one topic at a time (a node's callbacks, a bag's messages) made
  into the Shadow's samples, so that the node and `analyze shadow` feed it alike;
Its offline benchmark against simulated drifts is bench/shadow.py (python -m
rotor_impact_sim.bench.shadow).
"""
