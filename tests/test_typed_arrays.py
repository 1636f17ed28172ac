"""reports.typed_arrays: the plotly.js typed-array form decodes back to the same array."""
import base64

import numpy as np

from reports.typed_arrays import typed_array


def test_typed_array_round_trip_with_shape():
    a = np.arange(6, dtype=np.float64).reshape(2, 3) / 7
    spec = typed_array(a, np.float32)
    assert spec["dtype"] == "f4" and spec["shape"] == "2, 3"
    back = np.frombuffer(base64.b64decode(spec["bdata"]), dtype=np.float32).reshape(2, 3)
    assert np.array_equal(back, a.astype(np.float32))


def test_typed_array_one_dimensional_integers_have_no_shape():
    spec = typed_array([3, -1, 7], np.int32)
    assert spec["dtype"] == "i4" and "shape" not in spec
    assert np.frombuffer(base64.b64decode(spec["bdata"]), dtype=np.int32).tolist() == [3, -1, 7]
