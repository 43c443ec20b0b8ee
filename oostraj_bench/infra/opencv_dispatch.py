"""OpenCV's CPU dispatch, held at its baseline kernels while a model's pose solves run.

OpenCV picks SIMD kernels (AVX2, FMA3, AVX-512) by the CPU at run time, and their results differ
in the last bits. In an iterative solve (``cv2.solvePnP``'s Levenberg-Marquardt, a RANSAC
homography) a last bit can decide which minimum a window ends in: CalibratedPinhole's records
made on one machine differed on another by 29% and 99% in one test scene each (masked-v3,
static-v3), and the scene that differed moved when ``OPENCV_CPU_DISABLE=AVX,AVX2,FMA3`` turned
those kernels off here. ``cv2.setUseOptimized(False)`` makes every dispatch take the baseline
kernels (SSE2/SSE3 on x86-64), the same on every CPU of the architecture.
"""

from __future__ import annotations

import contextlib
from typing import Iterator


@contextlib.contextmanager
def opencv_baseline() -> Iterator[None]:
    """Within: OpenCV's optimised (CPU-dispatched) code paths off, as they were afterwards."""
    import cv2

    before = cv2.useOptimized()
    cv2.setUseOptimized(False)
    try:
        yield
    finally:
        cv2.setUseOptimized(before)
