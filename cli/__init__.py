"""The ``mvpose`` command line: thin click commands over the :mod:`mvpose` library."""

import os

# numpy asks the kernel for transparent huge pages on every large array (madvise).  Where the kernel has to
# compact memory to serve them, the first touch of a fresh array costs many times a normal page fault (the
# development VM: 24 MB in 285 ms instead of 8 ms), and the paper preset's tree traversal allocates hundreds
# of MB per frame: 30-40 % of its time (docs/estimate_speed.md).  Results do not depend on it.  Set before
# numpy loads; an explicit NUMPY_MADVISE_HUGEPAGE in the environment wins.
os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0")
