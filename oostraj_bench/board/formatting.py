"""Numbers as a board shows them: significant digits, so that rows differing in the third digit
read differently whether a task's errors are near 100 or near 0.1."""

from __future__ import annotations

import math

#: Significant digits of every figure on the board (means and interval bounds alike).
SIG_DIGITS = 3


def decimals_for(value: float, sig: int = SIG_DIGITS) -> int:
    """Decimals that show ``value`` with ``sig`` significant digits (0 for |value| >= 10**(sig-1),
    and for 0 or a non-finite value)."""
    if not math.isfinite(value) or value == 0:
        return 0
    return max(0, sig - 1 - math.floor(math.log10(abs(value))))


def fmt_sig(value: float, sig: int = SIG_DIGITS) -> str:
    """``value`` with ``sig`` significant digits (``n/a`` where not finite): 0.0912, 1.13, 87.6, 104."""
    if not math.isfinite(value):
        return "n/a"
    return f"{value:.{decimals_for(value, sig)}f}"


def fmt_interval(mean: float, lo: float, hi: float, sig: int = SIG_DIGITS) -> str:
    """``mean [lo, hi]``, the bounds with the decimals of the mean (``n/a`` where the mean is not
    finite; the bracket left out where the bounds are not)."""
    if not math.isfinite(mean):
        return "n/a"
    d = decimals_for(mean, sig)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{mean:.{d}f}"
    return f"{mean:.{d}f} [{lo:.{d}f}, {hi:.{d}f}]"


def md_escape(text: str) -> str:
    """``text`` safe inside a Markdown table cell: HTML-escaped (no raw tags), ``|`` and
    backticks escaped, line breaks removed."""
    from html import escape

    t = escape(str(text), quote=False).replace("|", "\\|").replace("`", "\\`")
    return " ".join(t.split())
