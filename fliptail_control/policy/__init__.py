"""Decisions as plain objects (no ROS): what a request to the designer means, and whether a design is safe to swim.

:mod:`~fliptail_control.policy.requests` turns a set_parameters request into a design or a refusal with its
reason; :mod:`~fliptail_control.policy.safety` predicts the gait a design leads to (its steady swing and the
switch from the gait in force) against the simulator's envelope and torque limit. The designer node only maps
parameters to these calls.
"""
