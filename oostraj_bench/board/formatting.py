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
    """``mean [lo, hi]``, each with ``sig`` significant digits of its own (``n/a`` where the mean
    is not finite; the bracket left out where the bounds are not): 65.2 [38.4, 117], not
    [38.4, 116.7]; 0.0000291 [0, 0.0000852], not [0.000000, ...]."""
    if not math.isfinite(mean):
        return "n/a"
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return fmt_sig(mean, sig)
    return f"{fmt_sig(mean, sig)} [{fmt_sig(lo, sig)}, {fmt_sig(hi, sig)}]"


#: The one interval convention of the board, named in its column headers.
INTERVAL = "95% CI"
#: What it means, for the board's notes and the headers' tooltips.
INTERVAL_NOTE = ("Brackets: the 95% bootstrap interval of the mean: over test scenes for one seed; for several "
                 "seeds (SUM only), over scenes and seeds (two-level bootstrap); a row of several seeds shows "
                 "the other metrics' mean over seeds, without an interval.")


def md_escape(text: str) -> str:
    """``text`` safe inside a Markdown table cell: HTML-escaped (no raw tags), ``|`` and
    backticks escaped, line breaks removed."""
    from html import escape

    t = escape(str(text), quote=False).replace("|", "\\|").replace("`", "\\`")
    return " ".join(t.split())
