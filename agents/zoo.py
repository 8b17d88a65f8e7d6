"""Command line: the model zoo (:mod:`agents.runs.zoo`).

    python -m agents.zoo list                       # the shipped entries and their numbers
    python -m agents.zoo check [NAME ...]           # evaluate again, compare with the records
    python -m agents.zoo add RUN_DIR --name NAME --page docs/PAGE.md --obs-noise 0 0.2 ...
    python -m agents.evaluate zoo:NAME              # under the entry's own protocol
    python -m agents.export zoo:NAME --format onnx --out policy.onnx

See docs/zoo.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from agents.runs.eval_flags import add_protocol_flags, protocol_from_args
from agents.runs.zoo import add_entry, check_entry, get_entry, list_entries

__all__ = ["build_parser", "format_entries", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m agents.zoo",
                                description="The model zoo: trained policies with their numbers.")
    sub = p.add_subparsers(dest="command", required=True)
    zoo_help = "a zoo directory (default: the one shipped in the package)"
    ls = sub.add_parser("list", help="list the entries")
    ls.add_argument("--zoo", type=Path, default=None, help=zoo_help)
    ls.add_argument("--json", action="store_true", help="one JSON object per entry")
    check = sub.add_parser("check", help="evaluate entries again and compare with their records")
    check.add_argument("names", nargs="*", help="entries (default: all)")
    check.add_argument("--zoo", type=Path, default=None, help=zoo_help)
    add = sub.add_parser("add", help="make an entry from a finished run, evaluated here")
    add.add_argument("run_dir", type=Path, help="a finished run directory")
    add.add_argument("--name", required=True, help="the entry's name (a plain name)")
    add.add_argument("--zoo", type=Path, default=None, help=zoo_help)
    add.add_argument("--page", default=None, help="the results page the entry stands for")
    add.add_argument("--headline", default=None, metavar="LEVEL",
                     help="the noise level whose numbers the page quotes (default: the first)")
    add.add_argument("--source", default=None, help="how the run was made (free text)")
    add.add_argument("--force", action="store_true", help="replace an existing entry")
    add_protocol_flags(add)
    return p


def format_entries(rows: Sequence[dict]) -> str:
    """The ``list`` table: one line per entry (the actor column is the network trained; the
    numbers are the mean return and fluctuation at the level the page quotes)."""
    head = ("name", "env", "algo", "actor", "methods", "seed", "page", "noise", "return",
            "fluct.", "size")
    lines = [[r["name"], r["env"].split("/")[-1], r["algo"], r["network"],
              ",".join(r["methods"]) or "-", r["seed"], r["page"] or "-", r["noise"],
              f"{r['return']:.4g}", f"{r['fluctuation']:.4g}", f"{r['bytes'] / 1024:.0f} KiB"]
             for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *lines, strict=False)]
    return "\n".join("  ".join(str(x).ljust(w) for x, w in zip(line, widths, strict=True))
                     .rstrip() for line in (head, *lines))


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "list":
            rows = [e.row() for e in list_entries(args.zoo)]
            if args.json:
                for row in rows:
                    print(json.dumps(row))
            elif rows:
                print(format_entries(rows))
            else:
                print("no entries")
            return 0
        if args.command == "add":
            protocol = protocol_from_args(args)
            entry = add_entry(args.run_dir, args.name, zoo=args.zoo, protocol=protocol,
                              page=args.page, headline=args.headline, source=args.source,
                              overwrite=args.force)
            print(format_entries([entry.row()]))
            print(f"wrote {entry.path}")
            return 0
        entries = ([get_entry(n, args.zoo) for n in args.names] if args.names
                   else list_entries(args.zoo))
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    bad = 0
    for entry in entries:
        result = check_entry(entry)
        bad += not result.matches
        print(f"{entry.name}: {'matches' if result.matches else 'DIFFERS'} (max relative "
              f"difference {result.max_rel_error:.2g} over every episode of "
              f"{len(result.now)} level(s))")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
