# The thesis circle with 10 ms of latency between the measurement and the actuators
# (e.g. motion capture and radio): the actuators get the command of 10 ms before.
name: circle_delay_10ms
reference: {kind: circle}
controller:
  kind: fslqr
  delay: 0.01        # s, a whole number of simulation.dt steps
