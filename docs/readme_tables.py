"""Write README's leaderboard summary and findings from the published records, so that every
figure README quotes is a record's (``tests/test_docs.py`` checks both blocks are current, and
that README's leaderboard section quotes no figure outside them)::

    python docs/readme_tables.py            # rewrite the blocks between the markers in README.md
    python docs/readme_tables.py --check    # exit 1 where README.md's blocks are not what the records give

The summary: test SUM (mean over seeds) of the main rows on every current task, ▼ where a
submission does not beat the task's better floor significantly (the board's mark), and the
number of seeds where there are several. The findings: per current task, the best submission and
how far it is from the reference, the reference against the better floor (is the task
discriminative?), the control against the better floor, and the submissions marked ▼.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from oostraj_bench.board.formatting import fmt_sig
from oostraj_bench.board.marks import BELOW_FLOOR, paired_difference
from oostraj_bench.board.rows import Row, group_rows
from oostraj_bench.board.task_info import deprecation, fixed_camera, ordered
from oostraj_bench.evaluation.results import read_records

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
RESULTS = REPO / "leaderboard" / "results"
START, END = "<!-- summary:start (python docs/readme_tables.py) -->", "<!-- summary:end -->"
FINDINGS_START, FINDINGS_END = "<!-- findings:start (python docs/readme_tables.py) -->", "<!-- findings:end -->"

#: The rows shown, by board label, in this order.
ROWS = ("True-camera reference", "RigPose", "WindowRigPose", "WindowRigPose (shared GPS + rig check)", "RigRefine", "EgoPinhole", "CalibratedPinhole", "HomographyCV", "OOSTraj",
        "OOSTraj (projective VPP) (paper's inputs)", "MeanBox", "ContextMean", "NearestContext",
        "RigPose (control: shuffled target)")


def _short(label: str) -> str:
    return label.split(" (", 1)[0] if label.startswith("True-camera reference") else label


def _cell(row: Row | None, floor: Row | None) -> str:
    if row is None:
        return "–"
    text = fmt_sig(row.value("sum")[0])
    if row.submission and floor is not None:
        d = paired_difference(row, floor)
        if d is not None and not d.hi < 0:
            text += f" {BELOW_FLOOR}"
    if len(row.records) > 1:
        text += f" ({len(row.records)} seeds)"
    return text


def summary(results: Path = RESULTS) -> str:
    """The Markdown table of :data:`ROWS` x the current tasks that have records."""
    records, _ = read_records(results)
    boards = [b for b in ordered(group_rows(records)) if not deprecation(b.task)]
    head = ["| model | " + " | ".join(f"{b.task}" + (" (fixed camera)" if fixed_camera(b.task) else "")
                                      for b in boards) + " |",
            "|---|" + "---|" * len(boards)]
    body = []
    for want in ROWS:
        cells = []
        for b in boards:
            rows = [r for r in b.rows if _short(r.label) == want and not r.untuned]
            floors = [r for r in b.rows if r.floor and np.isfinite(r.value("sum")[0])]
            floor = min(floors, key=lambda r: r.value("sum")[0]) if floors else None
            cells.append(_cell(rows[0] if rows else None, floor))
        if any(c != "–" for c in cells):
            body.append(f"| {want} | " + " | ".join(cells) + " |")
    n = {b.task: b.rows[0].records[0].n_windows.get("test", 0) for b in boards}
    foot = ("Test windows: " + ", ".join(f"{t} {n[t]:,}" for t in n) + ". Data: "
            + ", ".join(f"{b.task} `{b.task_hash[:12]}`" for b in boards) + ".")
    return "\n".join([START, "", *head, *body, "", foot, "", END])


def _below_floor(row: Row, floor: Row | None) -> bool:
    if floor is None:
        return False
    d = paired_difference(row, floor)
    return d is not None and not d.hi < 0


def findings(results: Path = RESULTS) -> str:
    """The findings block: one bullet per current task with records, every figure a record's."""
    records, _ = read_records(results)
    boards = [b for b in ordered(group_rows(records)) if not deprecation(b.task)]
    lines = [FINDINGS_START, ""]
    for b in boards:
        ok = [r for r in b.rows if np.isfinite(r.value("sum")[0])]
        floors = [r for r in ok if r.floor]
        floor = min(floors, key=lambda r: r.value("sum")[0]) if floors else None
        refs = [r for r in ok if r.reference and not r.untuned]
        ref = refs[0] if refs else None
        subs = sorted((r for r in ok if r.submission), key=lambda r: r.value("sum")[0])
        controls = [r for r in ok if r.control]
        parts = []
        if subs:
            best = subs[0]
            parts.append(f"best submission {best.label} {fmt_sig(best.value('sum')[0])}"
                         + (f" ({fmt_sig(best.value('sum')[0] / ref.value('sum')[0])} x the reference's "
                            f"{fmt_sig(ref.value('sum')[0])})" if ref is not None else ""))
        if ref is not None and floor is not None:
            parts.append(f"the better floor ({floor.label}) {fmt_sig(floor.value('sum')[0])}, "
                         f"{fmt_sig(floor.value('sum')[0] / ref.value('sum')[0])} x the reference")
        for c in controls:
            parts.append(f"{c.label} {fmt_sig(c.value('sum')[0])}")
        below = [r.label for r in subs if _below_floor(r, floor)]
        if below:
            parts.append("not significantly better than the better floor (▼): " + ", ".join(below))
        held = b.held_out_rows()
        if held:
            parts.append("on test scenes from the maintainers' secret seed: " + ", ".join(
                f"{label} {fmt_sig(new)} (public {fmt_sig(pub)})" for label, pub, new, _, _ in held))
        lines.append(f"- **{b.task}**: " + "; ".join(parts) + ".")
    return "\n".join(lines + ["", FINDINGS_END])


def replaced(text: str, block: str, start: str = START, end: str = END) -> str:
    """``text`` with its block between the markers ``start`` and ``end`` replaced by ``block``."""
    a, b = text.index(start), text.index(end) + len(end)
    return text[:a] + block + text[b:]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="compare instead of writing")
    args = ap.parse_args(argv)
    text = README.read_text(encoding="utf-8")
    new = replaced(replaced(text, summary()), findings(), FINDINGS_START, FINDINGS_END)
    if args.check:
        print(f"{README}: {'current' if new == text else 'out of date: run python docs/readme_tables.py'}")
        return 0 if new == text else 1
    README.write_text(new, encoding="utf-8")
    print(f"wrote the summary into {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
