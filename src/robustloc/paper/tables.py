"""``robustloc-tables``: the paper's tables (Markdown + LaTeX) from finished sweeps."""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from robustloc.paper.published import SCALES, TABLES


def main(argv: Sequence[str] | None = None) -> int:
    """``robustloc-tables (--sweeps DIR | --cells FILE ...) --out DIR [--scale smoke|cpu|paper]
    [--trunk NAME] [--table KEY ...] [--allow-mixed-hosts]``."""
    parser = argparse.ArgumentParser(
        prog="robustloc-tables",
        description="Write the paper's tables (Markdown + LaTeX) with this code's numbers from "
        "finished sweeps beside the published ones.",
    )
    parser.add_argument("--sweeps", type=Path, default=None,
                        help="folder holding one output folder per sweep (e.g. sweeps/smoke)")
    parser.add_argument("--cells", type=Path, action="append", default=[],
                        help="a cells.json of earlier tables: its cells fill those the sweeps "
                        "do not have (repeatable; e.g. docs/results/cpu/cells.json)")
    parser.add_argument("--allow-mixed-hosts", action="store_true",
                        help="write cells and tables whose runs come from different CPU models "
                        "or torch thread counts (each table then says which ran where)")
    parser.add_argument("--out", type=Path, required=True, help="folder to write the tables to")
    parser.add_argument("--scale", choices=SCALES, default=os.environ.get("SCALE", "smoke"),
                        help="which sweeps' runs to read (default: $SCALE, else smoke)")
    parser.add_argument("--trunk", default=None,
                        help="the trunk the runs started from (a conf/trunk choice: synthetic, "
                        "scratch, imagenet); default: the one each sweep config composes to")
    parser.add_argument("--table", action="append", choices=list(TABLES), dest="tables",
                        help="only this table (repeatable; default: all)")
    args = parser.parse_args(argv)
    # Imported after parsing: --help and argument errors answer without loading torch.
    from robustloc.paper.cells import Chained, RecordedCells
    from robustloc.paper.provenance import code_version, platform
    from robustloc.paper.render import SCALE_WARNINGS, MixedRuns, write_tables
    from robustloc.paper.sweeps import SweepResults, read_runs, trunk_weights

    if args.scale not in SCALES:
        parser.error(f"SCALE={args.scale!r}: expected one of {', '.join(SCALES)}")
    if args.sweeps is None and not args.cells:
        parser.error("give --sweeps, --cells or both")
    if args.sweeps is not None and not args.sweeps.is_dir():
        parser.error(f"--sweeps {args.sweeps}: no such folder")
    unknown = [k for k in args.tables or () if args.scale not in TABLES[k].scales]
    if unknown:
        parser.error(f"--table {unknown[0]}: exists at the "
                     f"{' / '.join(TABLES[unknown[0]].scales)} scale only")
    try:
        weights = trunk_weights(args.trunk) if args.trunk else None
    except ValueError as exc:
        parser.error(f"--trunk: {exc}")
    sources: list = [SweepResults(args.sweeps, args.scale, weights)] if args.sweeps else []
    for path in args.cells:
        try:
            recorded = RecordedCells(path)
        except ValueError as exc:
            parser.error(f"--cells {exc}")
        if recorded.scale != args.scale:
            parser.error(f"--cells {path}: cells of the {recorded.scale} scale, not {args.scale}")
        sources.append(recorded)
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out}: a file, not a folder")
    if args.sweeps is not None and not read_runs(args.sweeps):
        parser.error(f"--sweeps {args.sweeps}: no run folder in it (a folder with results.json "
                     "or .hydra/overrides.yaml, as robustloc-train -m writes); nothing written")
    command = shlex.join(["robustloc-tables", *(argv if argv is not None else sys.argv[1:])])
    provenance = f"Written by `{command}` at {code_version()} on {platform()}."
    chained = Chained(sources)
    try:
        filled = write_tables(chained, args.out, args.scale, args.tables, provenance,
                              args.allow_mixed_hosts)
    except MixedRuns as exc:
        parser.error(str(exc))
    except OSError as exc:
        parser.error(f"--out {args.out}: cannot write the tables ({exc.strerror or exc})")
    if args.scale in SCALE_WARNINGS:
        print(f"NOTE: {SCALE_WARNINGS[args.scale]}")
    for f in filled:
        total = len(f.table.cells_at(args.scale))
        print(f"Table {f.table.number} {f.table.key:<15} {f.filled}/{total} cells filled "
              f"-> {args.out / (f.table.key + '.md')}")
    print(f"All tables: {args.out / 'tables.md'}, {args.out / 'tables.tex'}")
    if len(sources) > 1:
        print(f"Seeds in more than one source: {chained.reproduced} with the same numbers, "
              f"{len(chained.conflicts)} differing (the first source's used)")
        for line in chained.conflicts:
            print(f"  differs: {line}")
    if not any(f.filled for f in filled):
        print(f"robustloc-tables: error: no cell filled from the runs in {args.sweeps} at the "
              f"{args.scale} scale (each table's notes say why, cell by cell)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

