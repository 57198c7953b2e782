"""docs/cli.md's option lists, written from the command line's own `--help`.

    .venv/bin/python tools/cli_reference.py          # rewrite the generated blocks in docs/cli.md
    .venv/bin/python tools/cli_reference.py --check  # exit 1 when a block is not what --help says

docs/cli.md is prose around blocks marked `<!-- help: companion sim -->` ... `<!-- end help -->`;
each block is the `--help` of that command at 100 columns. The prose is written by hand and
kept; the blocks are replaced. `tests/test_cli_reference.py` checks that every block lists
the options its command has (argparse's layout differs between Python versions, the
options do not).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parent.parent / "docs" / "cli.md"
BLOCK = re.compile(r"(<!-- help: (?P<command>[^>]+?) -->\n)(?P<body>.*?)(<!-- end help -->)", re.S)


def help_text(command: str) -> str:
    """The `--help` output of `command` ("companion sim", "sitl serve", "companion log recover")."""
    os.environ["COLUMNS"] = "100"  # argparse wraps to the terminal; the document does not have one
    program, *args = command.split()
    if program == "companion":
        from companion.cli import build_parser

        parser = build_parser(args[0] if args else None)
    elif program == "sitl":
        from sitl.cli import build_parser as sitl_parser

        parser = sitl_parser()
    else:
        raise ValueError(f"{command}: not a command of this project")
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
        parser.parse_args([*args, "--help"])
    return out.getvalue()


def blocks(text: str) -> dict[str, str]:
    """command -> the help text in its block of `text` (docs/cli.md)."""
    return {m["command"]: m["body"].removeprefix("```text\n").removesuffix("```\n") for m in BLOCK.finditer(text)}


def generated(text: str) -> str:
    return BLOCK.sub(lambda m: f"{m.group(1)}```text\n{help_text(m['command'])}```\n{m.group(4)}", text)


def main(argv: list[str]) -> int:
    text = DOC.read_text()
    new = generated(text)
    if "--check" in argv:
        if new != text:
            print(f"{DOC}: a block differs from --help; run tools/cli_reference.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(new)
    print(f"{DOC}: {len(blocks(new))} blocks written")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
