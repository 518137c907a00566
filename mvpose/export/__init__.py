"""Results out: TRC (Pose2Sim/OpenSim), JSON and BVH exports of estimated poses."""
