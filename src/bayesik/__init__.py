"""bayesik: least-squares and Bayesian inverse kinematics for planar chains and rotations."""

__version__ = "0.1.0"
