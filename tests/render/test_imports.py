import subprocess
import sys

import pytest
from numba.core import config

CODE = """
import mvpose.render.body_mesh, mvpose.render.rasterize, mvpose.render.edges
import mvpose.render.rim_vertices, mvpose.render.chamfer
from mvpose.render import _raster_kernels, _rim_kernels, _chamfer_kernels
from numba.core.registry import CPUDispatcher
kernels = {
    name: f
    for mod in (_raster_kernels, _rim_kernels, _chamfer_kernels)
    for name, f in vars(mod).items()
    if isinstance(f, CPUDispatcher)
}
print(len(kernels), sorted(name for name, f in kernels.items() if f.signatures))
"""


@pytest.mark.skipif(config.DISABLE_JIT, reason="NUMBA_DISABLE_JIT=1: there are no kernels")
def test_no_kernel_compiles_at_import():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, check=True, timeout=60)
    n, compiled = out.stdout.split(" ", 1)
    assert int(n) >= 10
    assert compiled.strip() == "[]"
