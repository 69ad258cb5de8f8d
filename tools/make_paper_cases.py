#!/usr/bin/env python3
"""Generate the case files of the paper matrices from their matrix.toml files.

    python tools/make_paper_cases.py            # write cases/paper/case_XX.toml and cases/paper_honeycomb/
    python tools/make_paper_cases.py --check    # exit 1 if a generated file is missing or out of date

The matrix files (``kind = "matrix"``) hold Table 3 of the reference study; the case
files are derived from them and must not be edited by hand.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from regolith_sim.config.errors import ConfigError  # noqa: E402
from regolith_sim.study.matrix import write_case_files  # noqa: E402

MATRICES = [ROOT / "cases" / "paper" / "matrix.toml", ROOT / "cases" / "paper_honeycomb" / "matrix.toml",
            ROOT / "cases" / "paper_patches" / "matrix.toml"]
GENERATOR = "tools/make_paper_cases.py"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only check that the files are up to date")
    ap.add_argument("matrices", nargs="*", type=Path, help="matrix files (default: the paper matrices)")
    args = ap.parse_args(argv)
    stale: list[Path] = []
    try:
        for m in args.matrices or MATRICES:
            cases, changed = write_case_files(m, generator=GENERATOR, check=args.check)
            stale += changed
            verb = "out of date" if args.check else "written"
            print(f"{m.relative_to(ROOT) if m.is_relative_to(ROOT) else m}: {len(cases)} cases, "
                  f"{len(changed)} {verb}")
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.check and stale:
        for p in stale:
            print(f"  {p}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
