"""Results out: TRC (Pose2Sim/OpenSim), JSON, BVH and C3D exports of estimated poses."""
