"""mvpose: markerless multi-view 3D upper-body pose estimation.

Implements Hofmann & Gavrila, "Multi-view 3D Human Pose Estimation in
Complex Environment", IJCV 96:103-124 (2012).  Importing the package is
cheap: no numba kernel compiles at import time.
"""

__version__ = "0.1.0"
