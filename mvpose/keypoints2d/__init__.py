"""2D keypoint detections per camera (OpenPose's JSON layout): skeletons, reading, subject choice, triangulation.

See :func:`~mvpose.keypoints2d.openpose_json.read_keypoints2d` (a detections
folder), :func:`~mvpose.keypoints2d.openpose_json.pick_subject` (the subject's
person per frame) and :func:`~mvpose.keypoints2d.triangulate.triangulate_keypoints`
(the triangulation baseline, ``mvpose triangulate-keypoints``).
"""
