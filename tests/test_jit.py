"""qr3d_slice.jit: kernels cached on disk, or compiled per process when no
cache directory can be found (instead of failing at import)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest


def test_no_writable_cache_directory_compiles_instead():
    # with no cache locator numba cannot cache at all (it raises when the
    # function is decorated): every kernel module then compiles in-process
    code = ("import numpy as np\n"
            "from qr3d_slice import bspline_numba as bn, projection_numba as pn\n"
            "from qr3d_slice.embed import trace_numba as tn\n"
            "from qr3d_slice.embed.height_field import HeightField\n"
            "from qr3d_slice.embed.trace_numba import first_hit_numba\n"
            "f = HeightField(0, 0, 0.1, np.zeros((12, 12)))\n"
            "t = first_hit_numba(f, [[0.2, 0.2, 0.5]], [[0.6, 0.0, -0.8]], 2.0)\n"
            "kinds = {type(k._cache).__name__ for k in (tn._trace_kernel, bn._kernel, pn._kernel)}\n"
            "print(','.join(sorted(kinds)), repr(float(t[0])))\n")
    env = dict(os.environ, NUMBA_CACHE_LOCATOR_CLASSES="ZipCacheLocator")
    env.pop("NUMBA_CACHE_DIR", None)
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=root, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    kinds, t = out.stdout.split()
    assert kinds == "NullCache" and float(t) == pytest.approx(0.625, abs=1e-12)


def test_kernels_are_cached_by_default():
    from qr3d_slice import bspline_numba, projection_numba
    from qr3d_slice.embed import trace_numba
    for k in (trace_numba._trace_kernel, trace_numba._obscurance_kernel,
              bspline_numba._kernel, projection_numba._kernel):
        assert type(k._cache).__name__ == "FunctionCache"
