"""The site read in headless Chromium (issue 26): on every page, the board's, each task's, each
model's and How to submit, no JavaScript error, every image loads, every sortable table sorts
both ways on a click, and nothing runs past the right edge at 1280 px (a laptop) nor at 420 px
(a phone). Checked on a site rendered here and on the published one (``leaderboard/``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.board.browser import chromium, probe
from tests.board.test_board_honesty import _rec

REPO = Path(__file__).resolve().parents[2]
WIDTHS = (1280, 420)


def _pages(site: Path) -> list[Path]:
    return sorted(p for p in site.rglob("*.html") if "superseded" not in p.parts and not p.name.startswith("."))


def _check(browser: str, page: Path, profile: Path) -> int:
    """Probe ``page`` at each width; return the number of sortable tables it checked."""
    for width, got in probe(browser, page, WIDTHS, profile).items():
        where = f"{page.name} at {width} px"
        assert got["errors"] == [], (where, got["errors"])
        assert got["width"] == [width, width] and got["wide"] == [], (where, got["width"], got["wide"])
        assert all(w > 0 for _, w in got["images"]), (where, got["images"])
        assert got["unsorted"] == [], (where, got["unsorted"])
    return got["tables"]


@pytest.fixture(scope="module")
def browser() -> str:
    found = chromium()
    if found is None:
        pytest.skip("no chromium installed (Debian package 'chromium'): the site is checked as text only")
    return found


def test_every_page_of_a_rendered_site_reads_and_sorts_in_a_browser(browser: str, tmp_path: Path) -> None:
    """Planted: the sort's direction reversed (asc = ... === 'asc' in board/sorting.py), the
    held-out table taken out of its scrolling box, or a model page's table not sortable, each
    fail it."""
    from oostraj_bench.evaluation.results import write_record

    res = tmp_path / "results"
    recs = [_rec("A", 0, {"pedestrian": (10.0, 30), "vehicle": (40.0, 12)}),
            _rec("B", 0, {"pedestrian": (20.0, 30), "vehicle": (5.0, 12)}),
            _rec("C with a long name that a narrow screen must wrap or scroll", 0, {"pedestrian": (15.0, 30), "vehicle": (25.0, 12)})]
    for r in recs:
        write_record(res, r)
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "oostraj_bench.cli", "leaderboard", "--results", str(res), "--html",
                    str(site / "index.html")], check=True, capture_output=True)
    pages = _pages(site)
    assert {p.relative_to(site).as_posix() for p in pages} >= {"index.html", "task-t.html", "submit.html", "models/a.html"}
    tables = {p.relative_to(site).as_posix(): _check(browser, p, tmp_path / "chrome") for p in pages}
    assert tables["index.html"] >= 2 and tables["task-t.html"] >= 1 and tables["models/a.html"] == 0, tables
    # a model on two tasks: its page's table sorts too
    import dataclasses

    for r in recs[:2]:
        write_record(res, dataclasses.replace(r, task="u", task_hash="f" * 64))
    subprocess.run([sys.executable, "-m", "oostraj_bench.cli", "leaderboard", "--results", str(res), "--html",
                    str(site / "index.html")], check=True, capture_output=True)
    assert _check(browser, site / "models" / "a.html", tmp_path / "chrome") == 1


def test_every_page_of_the_published_site_reads_and_sorts_in_a_browser(browser: str, tmp_path: Path) -> None:
    """The committed ``leaderboard/`` pages as a visitor opens them (from ``file://``), in a copy
    (the probe writes beside each page) without the records and checkpoints."""
    import shutil

    site = tmp_path / "leaderboard"
    shutil.copytree(REPO / "leaderboard", site, ignore=shutil.ignore_patterns("results", "superseded", "checkpoints"))
    pages = _pages(site)
    assert len(pages) >= 8 and site / "index.html" in pages
    tables = {p.relative_to(site).as_posix(): _check(browser, p, tmp_path / "chrome") for p in pages}
    assert tables["index.html"] >= 50, tables
