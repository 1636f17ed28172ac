"""Arrays in plotly.js's typed-array form: ``{"dtype": "f4", "bdata": <base64>, "shape": "r, c"}``.

plotly.js (since 2.28) reads figure data given as a base64 buffer with its element type; a page
holds its traces in this form at a fraction of the size of JSON number lists.
"""
from __future__ import annotations

import base64

import numpy as np

DTYPES = {"int8": "i1", "uint8": "u1", "int16": "i2", "uint16": "u2", "int32": "i4", "uint32": "u4",
          "float32": "f4", "float64": "f8"}  # plotly.js's names of the element types


def typed_array(v, dtype) -> dict:
    """``v`` as a C-contiguous array of ``dtype`` (one of :data:`DTYPES`), in the typed-array form."""
    a = np.ascontiguousarray(np.asarray(v, dtype=dtype))
    spec = {"dtype": DTYPES[str(a.dtype)], "bdata": base64.b64encode(a.data).decode("ascii")}
    if a.ndim > 1:
        spec["shape"] = ", ".join(str(n) for n in a.shape)
    return spec
