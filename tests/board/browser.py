"""Load a page of the site in headless Chromium and read what a reader would see (the tests of
the board's HTML).

A copy of the page gets two scripts: the first (in ``<head>``) records every JavaScript error;
the last (after the page's own, once the page and its images have loaded) measures the layout,
checks the images, sorts every sortable table by each of two columns, both ways, and writes what
it found as JSON into the DOM that ``--dump-dom`` prints.
"""

from __future__ import annotations

import html as html_lib
import json
import re
import shutil
import subprocess
from pathlib import Path

_CATCH = ("<script>window.__errors = []; window.addEventListener('error', function (e) "
          "{ window.__errors.push(String(e.message)); });</script>")

_PROBE = """<script>window.addEventListener('load', function () {
  var out = {errors: window.__errors, unsorted: [], tables: 0};
  try {
    // nothing overflows the page's width: every element outside a scrolling box and outside a
    // folded <details> ends inside the viewport, and the page does not scroll sideways
    var root = document.documentElement, wide = [];
    document.querySelectorAll('body *').forEach(function (el) {
      if (el.closest('.scroll') || el.closest('pre') || el.closest('details:not([open])')) { return; }
      var r = el.getBoundingClientRect();
      if (r.width > 0 && r.right > root.clientWidth + 1) { wide.push(el.tagName + '.' + el.className + ' ' + (el.textContent || '').slice(0, 40)); }
    });
    out.width = [root.scrollWidth, root.clientWidth]; out.wide = wide.slice(0, 5);
    out.images = Array.from(document.images).map(function (i) { return [i.getAttribute('src'), i.naturalWidth]; });
    // every sortable table: a click on a header sorts its column ascending, a second descending
    var key = function (row, col) {
      var c = row.cells[col];
      return {n: parseFloat(c.dataset.v), t: c.textContent};
    };
    var before = function (a, b) {   // a <= b in the page's own order (numbers, else the text)
      return (!isNaN(a.n) && !isNaN(b.n)) ? a.n <= b.n : a.t <= b.t;
    };
    document.querySelectorAll('table.board').forEach(function (t, k) {
      var heads = t.tHead ? Array.from(t.tHead.rows[0].cells) : [];
      var rows = function () { return Array.from(t.tBodies[0].rows); };
      if (heads.length < 2 || rows().length < 2) { return; }
      out.tables += 1;
      [heads.length - 1, 1].forEach(function (col) {
        [true, false].forEach(function (asc) {
          heads[col].click();
          var rs = rows();
          for (var i = 1; i < rs.length; i++) {
            var a = key(rs[i - 1], col), b = key(rs[i], col);
            if (!(asc ? before(a, b) : before(b, a))) {
              out.unsorted.push(k + ':' + col + (asc ? ' asc' : ' desc')); break;
            }
          }
        });
      });
    });
  } catch (e) { out.errors.push('probe: ' + e); }
  var doc = window.parent.document;   // the frame's page: --dump-dom prints the outer page
  var pre = doc.createElement('pre'); pre.id = 'probe-' + window.frameElement.dataset.width;
  pre.textContent = JSON.stringify(out);
  doc.body.appendChild(pre);
});</script>"""


def chromium() -> str | None:
    """Debian's Chromium, or None where it is not installed."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def flags(browser: str, profile: Path) -> list[str]:
    """Headless Chromium on a closed network: no background connections, its own profile."""
    return [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic", "--hide-scrollbars",
            f"--user-data-dir={profile}"]


def probe(browser: str, page: Path, widths: tuple[int, ...], profile: Path) -> dict[int, dict]:
    """Open a probed copy of ``page`` (beside it, so that its relative links hold) in one frame
    per width of ``widths`` (CSS px; Chromium's headless window is at least 500 px: a frame gives
    any width), all in one Chromium, and return per width what the probe found: ``errors``,
    ``width`` [scroll, client], ``wide`` (elements past the right edge), ``images`` [src, natural
    width], ``tables`` (sortable tables checked) and ``unsorted`` (table:column direction where a
    click did not sort)."""
    text = page.read_text(encoding="utf-8")
    assert text.count("<head>") == 1 and text.count("</body>") == 1, page
    copy = page.with_name(f".probe-{page.name}")
    frame = page.with_name(f".probe-frame-{page.name}")
    copy.write_text(text.replace("<head>", "<head>" + _CATCH).replace("</body>", _PROBE + "</body>"), encoding="utf-8")
    frames = "".join(f"<iframe src='{copy.name}' data-width='{w}' style='display:block;width:{w}px;height:900px;border:0'>"
                     "</iframe>" for w in widths)
    frame.write_text(f"<!doctype html><html><head></head><body style='margin:0'>{frames}</body></html>", encoding="utf-8")
    try:
        dom = subprocess.run(flags(browser, profile) + ["--allow-file-access-from-files", "--window-size=1400,900",
                                                        "--dump-dom", frame.as_uri()],
                             capture_output=True, text=True, timeout=120)
    finally:
        copy.unlink()
        frame.unlink()
    assert dom.returncode == 0, dom.stderr[-1000:]
    out = {}
    for w in widths:
        found = re.search(rf"<pre id=\"probe-{w}\">(.*?)</pre>", dom.stdout, re.S)
        assert found, f"{page} at {w} px: the probe did not run: " + dom.stdout[-500:]
        out[w] = json.loads(html_lib.unescape(found.group(1)))
    return out
