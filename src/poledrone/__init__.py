"""poledrone: experiment runner for the frequency-shaped LQR of a pole-balancing quadcopter."""

__version__ = "0.1.0"
