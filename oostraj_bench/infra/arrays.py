"""Array type aliases for the public API, as av2-api names them: the dtype in the name, the shape
and units in each function's docstring (``Args:`` / ``Returns:``).

Shape letters used throughout: B windows, T observed frames, T_pred future frames, L = T +
T_pred, N context slots, M calibration slots, Tc calibration samples, K modes, A agents, F frames.
Boxes are ``[x_min, y_min, w, h]`` px; world positions ``(x, y)`` m; headings rad.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

NDArrayFloat = npt.NDArray[np.float64]
NDArrayFloat32 = npt.NDArray[np.float32]
NDArrayInt = npt.NDArray[np.int64]
NDArrayBool = npt.NDArray[np.bool_]
NDArrayObject = npt.NDArray[np.object_]
#: Any float array a function accepts (converted to float64 inside).
ArrayLike = npt.ArrayLike
