"""Temporal integration (§3.7): List Viterbi trajectories over a sliding window, Kalman prediction, inverse kinematics."""
