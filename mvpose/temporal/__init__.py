"""Temporal integration (§3.7): List Viterbi trajectories, Kalman prediction, inverse kinematics."""
