"""Write the command line's reference (``docs/cli.md``) from the parser itself, so that it cannot
drift from the code (``tests/test_docs.py`` checks it is current)::

    python docs/cli_reference.py            # rewrite docs/cli.md
    python docs/cli_reference.py --check    # exit 1 where docs/cli.md is not what the parser gives
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from oostraj_bench.cli_parser import COMMANDS, HelpFormatter, build_parser

OUT = Path(__file__).resolve().parent / "cli.md"


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _option_row(action: argparse.Action, fmt: HelpFormatter) -> str:
    names = ", ".join(f"`{o}`" for o in action.option_strings) or f"`{action.dest}`"
    if action.choices and not isinstance(action, argparse._SubParsersAction):
        names += " " + "{" + ",".join(str(c) for c in action.choices) + "}"
    text = fmt._get_help_string(action) % {"default": action.default} if action.help else ""
    if action.required and action.option_strings:
        text += " (required)"
    return f"| {names} | {_cell(text)} |"


def reference() -> str:
    """``docs/cli.md``: every command with its help and a table of its arguments and options."""
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    lines = ["# The `oostraj` command line", "",
             "Generated from the parser by `python docs/cli_reference.py`; do not edit. Every user error is one "
             "line `oostraj: error: ...` on stderr with exit status 2; `--debug` (before or after the command) "
             "also prints its traceback.", ""]
    lines += [f"- [`oostraj {name}`](#oostraj-{name}): {text}" for name, text, _ in COMMANDS] + [""]
    for name, text, _ in COMMANDS:
        s = sub.choices[name]
        fmt = HelpFormatter(f"oostraj {name}")
        usage = " ".join(s.format_usage().split())[len("usage: "):]
        lines += [f"## oostraj {name}", "", text[0].upper() + text[1:] + ".", "", "```", usage, "```", ""]
        rows = [_option_row(a, fmt) for a in s._actions if a.help != argparse.SUPPRESS and a.dest != "help"]
        if rows:
            lines += ["| argument | what it is |", "|---|---|", *rows, ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="compare instead of writing")
    args = ap.parse_args(argv)
    text = reference()
    if args.check:
        same = OUT.is_file() and OUT.read_text(encoding="utf-8") == text
        print(f"{OUT}: {'current' if same else 'out of date: run python docs/cli_reference.py'}")
        return 0 if same else 1
    OUT.write_text(text, encoding="utf-8")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
